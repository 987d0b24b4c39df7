"""The portal in the prototype: the spec's structure as bodies, its sway hinges and statics.

The crane spec gives the structure's mass and centre-of-mass height, not its members. The
prototype splits it into the parts a portal crane is built of (SI units: m, kg, kg*m^2, N):

* four bogies at the corners ``A1, A2, B1, B2`` (rail ``A`` at ``x = -span/2``, end ``1`` at
  ``y = -base/2``), :data:`BOGIE_SHARE` of the mass, their centres one wheel radius above the
  ground rails: the base body, which travels along ``y``, heaves and tilts both ways on the
  four corner contacts;
* two sill beams along the rails on the bogies, :data:`SILL_DEPTH` deep;
* two legs (one per rail, each spanning the base) from the sill tops to the girder,
  :data:`LEG_SHARE` of the mass;
* the girder, :data:`GIRDER_DEPTH` deep with its rail top at ``rail_height``; its share and the
  sills' are solved so that the whole keeps the spec's ``cm_height``.

Members are uniform boxes :data:`MEMBER_WIDTH` thick. Legs and girder turn together on two
flexible hinges at the sill tops (sway across the rails about ``y``, along the rails about
``x``): the portal's first sway modes. Each hinge's stiffness is the closed form of
:func:`sway_hinges`: ``k = (2 pi f)^2 I + g sum(m h)`` with ``I`` the inertia about the hinge
of what sways rigidly on it (legs, girder, the trolley at mid-span) and ``sum(m h)`` its
weight's moment arm above the hinge, which a swaying frame must also carry (P-delta), so that
the frame sways freely at the spec's ``sway_frequency_x/y`` with ``sway_damping_x/y``; the
hinge itself is stiffer by the base's rocking on its corners, in series with it, and its
damper stronger by the square of the hinge's share of the frame's rotation. The
hoisted load hangs on its rope and is not in ``I``: at a sway frequency far above the load's
pendulum frequency it barely moves, and its rope's pull changes the sway frequency by well
under 1% for the preset's 20 t gate on 12 m of rope (the rope's horizontal restoring force
``m g / l`` against the weight's P-delta at the drum).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cranesense.physics.model import PORTAL_CHANNELS
from cranesense.physics.portal import CORNER_SIGNS as _CORNER_SIGNS
from cranesense.physics.portal import MARGIN_CAP
from cranesense.spec import CORNERS, CraneSpec

__all__ = [
    "CORNER_SIGNS",
    "MARGIN_CAP",
    "PORTAL_CHANNELS",
    "PortalLayout",
    "SwayHinge",
    "portal_layout",
    "stability_margin",
    "static_corner_loads",
    "sway_hinges",
]

CORNER_SIGNS = np.array(_CORNER_SIGNS)
"""``(x, y)`` sign of each corner ``A1, A2, B1, B2`` (times ``span/2``, ``base/2``): the reduced
model's."""

LEG_SHARE = 0.35
"""Legs' share of the structure's mass (the preset's provenance: about a third in the legs)."""
BOGIE_SHARE = 0.02
"""The four bogies' share of the structure's mass."""
SILL_DEPTH = 1.0
"""Depth of a sill beam [m]; its top is the sway hinges' height."""
GIRDER_DEPTH = 2.0
"""Depth of the girder below its rail top [m]."""
MEMBER_WIDTH = 1.0
"""Thickness of legs, sill beams and bogies across the rails, and the girder's overhang [m]."""


@dataclass(frozen=True)
class Part:
    """A member of the portal: mass [kg], centre ``pos`` from the corners' centre at
    ground-rail level [m], box ``size`` (full lengths) [m] and principal inertia about its
    centre [kg*m^2]."""

    name: str
    mass: float
    pos: np.ndarray
    size: np.ndarray

    @property
    def inertia(self) -> np.ndarray:
        a, b, c = self.size
        return self.mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


@dataclass(frozen=True)
class PortalLayout:
    """The portal's members and hinges (see the module notes)."""

    span: float
    base: float
    rail_height: float
    hinge_height: float
    bogie_radius: float
    parts: dict[str, Part]

    @property
    def corners(self) -> np.ndarray:
        """``(x, y)`` of the corners ``A1, A2, B1, B2`` [m], shape (4, 2)."""
        return CORNER_SIGNS * np.array([self.span / 2.0, self.base / 2.0])

    def mass(self) -> float:
        return sum(p.mass for p in self.parts.values())

    def com(self) -> np.ndarray:
        return sum(p.mass * p.pos for p in self.parts.values()) / self.mass()


def portal_layout(crane: CraneSpec) -> PortalLayout:
    """The structure of a crane with a portal split into members (module notes).

    Raises
    ------
    ValueError
        Where the crane has no portal, or its ``cm_height`` cannot be reached with the legs'
        share (it must lie between the sills' and the girder's heights).
    """
    ga = crane.gantry
    if not ga.has_portal:
        raise ValueError(f"crane {crane.name!r} has no portal (gantry.span and the rest)")
    a, b, h_rail, r = ga.span / 2.0, ga.base / 2.0, ga.rail_height, ga.wheel_radius
    hinge = 2.0 * r + SILL_DEPTH
    z_sill = 2.0 * r + 0.5 * SILL_DEPTH
    z_girder = h_rail - 0.5 * GIRDER_DEPTH
    leg_height = z_girder - 0.5 * GIRDER_DEPTH - hinge
    if leg_height <= 0.0:
        raise ValueError(f"gantry.rail_height = {h_rail:g} m leaves no room for the legs")
    z_leg = hinge + 0.5 * leg_height
    m = ga.mass
    # the girder's share keeps the centre of mass at cm_height
    rest = 1.0 - BOGIE_SHARE - LEG_SHARE
    f_girder = (ga.cm_height - BOGIE_SHARE * r - LEG_SHARE * z_leg - rest * z_sill) / (
        z_girder - z_sill
    )
    if not 0.0 < f_girder < rest:
        raise ValueError(
            f"gantry.cm_height = {ga.cm_height:g} m cannot be reached with the legs' share "
            f"{LEG_SHARE:g} (between {rest * z_sill + LEG_SHARE * z_leg:.3g} and "
            f"{rest * z_girder + LEG_SHARE * z_leg:.3g} m)"
        )
    w = MEMBER_WIDTH
    parts: dict[str, Part] = {}
    for c, (sx, sy) in zip(CORNERS, CORNER_SIGNS, strict=True):
        parts[f"bogie_{c}"] = Part(
            f"bogie_{c}", m * BOGIE_SHARE / 4.0, np.array([sx * a, sy * b, r]),
            np.array([w, 4.0 * r, 2.0 * r]),
        )  # fmt: skip
    for rail, sx in (("A", -1.0), ("B", 1.0)):
        parts[f"sill_{rail}"] = Part(
            f"sill_{rail}", m * (rest - f_girder) / 2.0, np.array([sx * a, 0.0, z_sill]),
            np.array([w, 2.0 * b, SILL_DEPTH]),
        )  # fmt: skip
        parts[f"leg_{rail}"] = Part(
            f"leg_{rail}", m * LEG_SHARE / 2.0, np.array([sx * a, 0.0, z_leg]),
            np.array([w, 2.0 * b, leg_height]),
        )  # fmt: skip
    width = crane.trolley.rail_gauge + w
    parts["girder"] = Part(
        "girder", m * f_girder, np.array([0.0, 0.0, z_girder]),
        np.array([2.0 * a + w, width, GIRDER_DEPTH]),
    )  # fmt: skip
    return PortalLayout(ga.span, ga.base, h_rail, hinge, r, parts)


SWAYING = ("leg_A", "leg_B", "girder")
"""The members that turn on the sway hinges."""


@dataclass(frozen=True)
class SwayHinge:
    """One sway hinge: stiffness [N*m/rad], damping [N*m*s/rad], the rigid inertia about it
    [kg*m^2], the weight moment ``g sum(m h)`` [N*m] of what it carries and the stiffness
    ``(2 pi f)^2 I + g sum(m h)`` of the frame as a whole, hinge and rocking base in series
    [N*m/rad]."""

    stiffness: float
    damping: float
    inertia: float
    weight_moment: float
    frame_stiffness: float


def sway_hinges(crane: CraneSpec, layout: PortalLayout | None = None) -> dict[str, SwayHinge]:
    """The hinges ``"x"`` (sway across the rails, about ``y``) and ``"y"`` (along them, about
    ``x``), tuned to the spec's sway frequencies and damping (module notes).

    What sways rigidly: legs, girder and the whole trolley at mid-span (its spec mass, centre
    of mass and pitch and roll inertias).
    """
    lay = layout if layout is not None else portal_layout(crane)
    ga, tr = crane.gantry, crane.trolley
    g = crane.environment.gravity
    members = [lay.parts[n] for n in SWAYING]
    trolley_pos = np.array([tr.cm_offset_x, tr.cm_offset_y, lay.rail_height + tr.cm_height])
    out = {}
    for axis, freq, zeta, own, across in (
        ("x", ga.sway_frequency_x, ga.sway_damping_x, 1, 0),
        ("y", ga.sway_frequency_y, ga.sway_damping_y, 0, 1),
    ):
        inertia = 0.0
        moment = 0.0
        for part in members:
            dz = part.pos[2] - lay.hinge_height
            inertia += part.inertia[own] + part.mass * (part.pos[across] ** 2 + dz * dz)
            moment += part.mass * dz
        dz = trolley_pos[2] - lay.hinge_height
        spec_inertia = tr.inertia_pitch if axis == "x" else tr.inertia_roll
        inertia += spec_inertia + tr.mass * (trolley_pos[across] ** 2 + dz * dz)
        moment += tr.mass * dz
        omega = 2.0 * math.pi * freq
        target = omega * omega * inertia + g * moment
        # the base rocks on its corners under the hinge's moment and the frame's shear at the
        # hinge's height: the hinge is that much stiffer, so that the crane sways at the spec's
        # frequency (series springs; the shear is the swaying weights' inertia, m h / I of
        # the moment)
        lever = (ga.span if axis == "x" else ga.base) / 2.0
        rocking = 4.0 * ga.corner_stiffness * lever * lever
        shear = 1.0 + lay.hinge_height * moment / inertia
        if target * shear >= rocking:
            raise ValueError(
                f"gantry.sway_frequency_{axis} = {freq:g} Hz is above what the corner supports "
                "allow the portal (its base rocks softer than the frame would sway)"
            )
        stiffness = target / (1.0 - shear * target / rocking)
        # the damper across the hinge turns by the hinge's share of the frame's rotation,
        # target / stiffness: it must be stronger by that share squared
        share = target / stiffness
        out[axis] = SwayHinge(
            stiffness=stiffness,
            damping=2.0 * zeta * omega * inertia / (share * share),
            inertia=inertia,
            weight_moment=g * moment,
            frame_stiffness=target,
        )
    return out


def static_corner_loads(
    span: float, base: float, weight: float, moment_x: float, moment_y: float
) -> np.ndarray:
    """Corner loads ``A1, A2, B1, B2`` at rest on four equal supports [N].

    ``weight`` is the whole crane's [N]; ``moment_x = sum(W_i x_i)`` and ``moment_y =
    sum(W_i y_i)`` its loads' moments about the corners' centre [N*m] (a horizontal force
    ``F_x`` at height ``h`` adds ``F_x h`` to ``moment_x``). Four equal springs at a
    rectangle's corners: ``N_c = W/4 + M_x x_c / (4 (span/2)^2) + M_y y_c / (4 (base/2)^2)``.
    """
    corners = CORNER_SIGNS * np.array([span / 2.0, base / 2.0])
    a2, b2 = (span / 2.0) ** 2, (base / 2.0) ** 2
    return (
        weight / 4.0 + moment_x * corners[:, 0] / (4.0 * a2) + moment_y * corners[:, 1] / (4.0 * b2)
    )


def stability_margin(
    loads: np.ndarray, span: float, base: float, weight: float, com_x: float, com_y: float
) -> float:
    """Stabilising over overturning moment about the current tipping line [-].

    For each candidate line (rail ``B``, rail ``A``, end ``2``, end ``1``) the stabilising
    moment is the whole crane's weight at its centre of mass (``com_x``, ``com_y`` from the
    corners' centre) about it; the corners resist the rest, so the overturning moment is the
    stabilising one less the corner loads' moment about the line (what wind and inertia add).
    The lowest ratio over the lines with an overturning moment is the margin, at most
    :data:`MARGIN_CAP`.
    """
    a, b = span / 2.0, base / 2.0
    n_a, n_b = loads[0] + loads[1], loads[2] + loads[3]
    n_1, n_2 = loads[0] + loads[2], loads[1] + loads[3]
    best = MARGIN_CAP
    for stab, resist in (
        (weight * (a - com_x), 2.0 * a * n_a),  # about rail B: rail A's corners resist
        (weight * (a + com_x), 2.0 * a * n_b),  # about rail A
        (weight * (b - com_y), 2.0 * b * n_1),  # about end 2
        (weight * (b + com_y), 2.0 * b * n_2),  # about end 1
    ):
        over = stab - resist
        if over * MARGIN_CAP > stab:
            best = min(best, stab / over)
    return best
