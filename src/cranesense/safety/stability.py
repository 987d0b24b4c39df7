"""The portal's statics: corner loads at rest, overturning and the critical wind speeds.

Closed forms from the crane spec alone, shared by ``cranesense stability``, the portal criteria
and the tests that hold the simulations to them (REFERENCE.md, storm stability):

* Corner loads at rest: the base on four equal corner springs, ``N_c = F/4 + M_x x_c / (4 a^2)
  + M_y y_c / (4 b^2)`` with ``a = span/2``, ``b = base/2``, ``F`` the weight of structure,
  trolley and hoisted load, ``M_x``, ``M_y`` the moments of the trolley's loads about the
  portal's centre (trolley at ``x`` from mid-span).
* Overturning by a steady wind across the rails (along ``x``) about the leeward rail, or along
  them about the leeward end: ``M_ov = q_ref sum(C A h f(h)^2)`` over the structure (at its
  centre of pressure), the trolley (at its centre of pressure on the girder) and the hoisted
  load (its wind reaches the girder through the rope at the sheave: the swing that carries it
  there moves the load's weight by as much as the wind's lever below the sheave); ``f`` is the
  height profile's speed factor (trolley and load at the girder's height, as the model has it).
* Stabilising moment: the weights about the same line, ``(W_s + P) a -+ M_x``.
* Stability margin ``M_stab / M_ov``; critical wind where it is 1:
  ``v = sqrt(M_stab / (0.5 rho sum(C A h f^2)))``.
* Sliding: :mod:`cranesense.safety.storm` (its drag areas with the profile's factors).

Wind speeds are at the scenario's reference height; second-order effects (the tilt and sway
moving the weights, P-delta) are left out, as in the model. SI units: m, m/s, kg, N, N*m.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from cranesense.safety import storm
from cranesense.spec import CORNERS, WHEELS, CraneSpec

DIRECTIONS: dict[str, float] = {
    "+x": 0.0,
    "-x": math.pi,
    "+y": math.pi / 2,
    "-y": -math.pi / 2,
}
"""The four wind directions of the statics (towards which the wind blows) [rad]."""


def _portal(crane: CraneSpec) -> None:
    if not crane.gantry.has_portal:
        raise ValueError(
            f"crane {crane.name!r} has no portal: its [gantry] lacks span, base and the rest"
        )


def speed_factor(crane: CraneSpec, height: float) -> float:
    """The height profile's wind speed at ``height`` over the scenario's speed [-].

    The same as :func:`cranesense.physics.wind.speed_factor` (safety imports spec only).
    """
    ae = crane.aerodynamics
    if ae.height_profile == "none":
        return 1.0
    ratio = height / ae.reference_height
    if ae.height_profile == "power":
        return ratio**ae.profile_exponent
    return (ratio**0.14 + 0.4) / 1.4  # the square root of the pressure factor


def trolley_moments(crane: CraneSpec, trolley_x: float, hoisted_mass: float) -> tuple[float, float]:
    """Moments ``sum(x N)``, ``sum(y N)`` of the trolley's loads about the portal's centre [N*m].

    The trolley's centre of mass is at ``trolley_x`` from mid-span and on the portal's
    centre line along ``y`` (as the model places it); the rope pulls at the sheave.
    """
    tr = crane.trolley
    g = crane.environment.gravity
    hung = max(hoisted_mass, 0.0) * g
    mx = (tr.mass * g + hung) * trolley_x + hung * (tr.sheave_offset_x - tr.cm_offset_x)
    my = hung * (tr.sheave_offset_y - tr.cm_offset_y)
    return mx, my


def static_corner_loads(
    crane: CraneSpec, trolley_x: float, hoisted_mass: float
) -> dict[str, float]:
    """Corner loads at rest, no wind, with the trolley at ``trolley_x`` [N] (``CORNERS``)."""
    _portal(crane)
    ga = crane.gantry
    total = storm.gantry_weight(crane, hoisted_mass)
    mx, my = trolley_moments(crane, trolley_x, hoisted_mass)
    a, b = ga.span / 2.0, ga.base / 2.0
    out = {}
    for name, (sx, sy) in zip(CORNERS, ((-1, -1), (-1, 1), (1, -1), (1, 1)), strict=True):
        out[name] = total / 4.0 + mx * sx * a / (4 * a * a) + my * sy * b / (4 * b * b)
    return out


def static_corner_load_array(
    crane: CraneSpec, trolley_x: np.ndarray, hoisted_mass: float
) -> np.ndarray:
    """:func:`static_corner_loads` for many trolley positions, shape ``(n, 4)`` [N]."""
    x = np.asarray(trolley_x, dtype=float)
    base = np.array(list(static_corner_loads(crane, 0.0, hoisted_mass).values()))
    per_metre = np.array(list(static_corner_loads(crane, 1.0, hoisted_mass).values())) - base
    return base[None, :] + x[:, None] * per_metre[None, :]


@dataclass(frozen=True)
class WindPart:
    """One body the wind pushes: drag area ``C A`` [m^2], height [m], speed factor [-]."""

    name: str
    drag_area: float
    height: float
    factor: float


def wind_parts(
    crane: CraneSpec,
    axis: str,
    hoisted_mass: float,
    gate_area: tuple[float, float] | None = None,
) -> list[WindPart]:
    """The structure, trolley and hoisted load facing a wind along ``axis`` (``x`` or ``y``)."""
    _portal(crane)
    ae, tr, ho, ga = crane.aerodynamics, crane.trolley, crane.hoist, crane.gantry
    gx, gy = (crane.gate.area_x, crane.gate.area_y) if gate_area is None else gate_area
    if not storm.gate_hoisted(crane, hoisted_mass) and gate_area is None:
        gx = gy = 0.0
    at_girder = speed_factor(crane, ga.rail_height)
    if axis == "x":
        structure, h_cp = ga.windward_area_x, ga.cp_height_x
        trolley, load = tr.windward_area_x, ho.lifting_beam_area_x + gx
    elif axis == "y":
        structure, h_cp = ga.windward_area_y, ga.cp_height_y
        trolley, load = tr.windward_area_y, ho.lifting_beam_area_y + gy
    else:
        raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
    return [
        WindPart(
            "structure", ae.drag_coefficient_gantry * structure, h_cp, speed_factor(crane, h_cp)
        ),
        WindPart(
            "trolley",
            ae.drag_coefficient_trolley * trolley,
            ga.rail_height + tr.cp_height,
            at_girder,
        ),
        WindPart(
            "load", ae.drag_coefficient_gate * load, ga.rail_height + tr.sheave_height, at_girder
        ),
    ]


def overturning_per_pressure(parts: Sequence[WindPart]) -> float:
    """``sum(C A h f^2)``: overturning moment per reference dynamic pressure [m^3]."""
    return sum(p.drag_area * p.height * p.factor**2 for p in parts)


def stabilising_moment(
    crane: CraneSpec, direction: str, trolley_x: float, hoisted_mass: float
) -> float:
    """Moment of the weights about the leeward line of a wind towards ``direction`` [N*m]."""
    _portal(crane)
    ga = crane.gantry
    total = storm.gantry_weight(crane, hoisted_mass)
    mx, my = trolley_moments(crane, trolley_x, hoisted_mass)
    if direction in ("+x", "-x"):
        return total * ga.span / 2.0 - (mx if direction == "+x" else -mx)
    if direction in ("+y", "-y"):
        return total * ga.base / 2.0 - (my if direction == "+y" else -my)
    raise ValueError(f"direction must be one of {list(DIRECTIONS)}, got {direction!r}")


def stability_margin(
    crane: CraneSpec,
    wind_speed: float | np.ndarray,
    direction: str,
    trolley_x: float,
    hoisted_mass: float,
    gate_area: tuple[float, float] | None = None,
) -> np.ndarray:
    """Stabilising over overturning moment in a steady wind towards ``direction`` [-].

    ``inf`` without wind.
    """
    parts = wind_parts(crane, direction[1], hoisted_mass, gate_area)
    q = 0.5 * crane.aerodynamics.air_density * np.asarray(wind_speed, dtype=float) ** 2
    over = q * overturning_per_pressure(parts)
    stab = stabilising_moment(crane, direction, trolley_x, hoisted_mass)
    with np.errstate(divide="ignore"):
        return np.where(over > 0.0, stab / np.where(over > 0.0, over, 1.0), np.inf)


def overturning_wind_speed(
    crane: CraneSpec,
    axis: str,
    trolley_x: float,
    hoisted_mass: float,
    gate_area: tuple[float, float] | None = None,
) -> float:
    """Lowest steady wind along ``axis`` (either way) at which the portal's margin is 1 [m/s]."""
    per_q = overturning_per_pressure(wind_parts(crane, axis, hoisted_mass, gate_area))
    if per_q <= 0.0:
        return math.inf
    stab = min(stabilising_moment(crane, f"{sign}{axis}", trolley_x, hoisted_mass) for sign in "+-")
    if stab <= 0.0:
        return 0.0
    return math.sqrt(stab / (0.5 * crane.aerodynamics.air_density * per_q))


def sliding_drag_area(
    crane: CraneSpec,
    carriage: str,
    hoisted_mass: float,
    gate_area: tuple[float, float] | None = None,
) -> float:
    """:func:`cranesense.safety.storm.drag_area` with the height profile's factors [m^2].

    Without a profile the two are equal; with one the structure's wind is taken at its centre
    of pressure along ``y``, the trolley's and the load's at the girder (as in the model).
    """
    if crane.aerodynamics.height_profile == "none" or not crane.gantry.has_portal:
        return storm.drag_area(crane, carriage, hoisted_mass, gate_area)
    axis = "x" if carriage == "trolley" else "y"
    parts = wind_parts(crane, axis, hoisted_mass, gate_area)
    if carriage == "trolley":
        parts = [p for p in parts if p.name != "structure"]
    return sum(p.drag_area * p.factor**2 for p in parts)


def critical_winds(
    crane: CraneSpec,
    hoisted_mass: float,
    trolley_x: float,
    wheel_loads: Mapping[str, float],
    adhesion_factor: float = 1.0,
) -> dict[str, float]:
    """The contract's critical wind speeds [m/s] at the scenario's reference height.

    ``overturn_across_rails``, ``overturn_along_rails`` (the portal's margin 1, either way),
    ``slide_braked``, ``slide_clamped`` (the gantry on its brakes, and with its rail clamps
    set as well), ``trolley_slide_braked`` (the trolley on its brakes, its wheel loads at rest
    ``wheel_loads`` in ``WHEELS`` order or by name).
    """
    loads = [float(wheel_loads[w]) for w in WHEELS]
    return {
        "overturn_across_rails": overturning_wind_speed(crane, "x", trolley_x, hoisted_mass),
        "overturn_along_rails": overturning_wind_speed(crane, "y", trolley_x, hoisted_mass),
        "slide_braked": storm.sliding_wind_speed(
            crane,
            storm.gantry_hold(crane, hoisted_mass, True, adhesion_factor=adhesion_factor),
            sliding_drag_area(crane, "gantry", hoisted_mass),
        ),
        "slide_clamped": storm.sliding_wind_speed(
            crane,
            storm.gantry_hold(crane, hoisted_mass, True, True, adhesion_factor=adhesion_factor),
            sliding_drag_area(crane, "gantry", hoisted_mass),
        ),
        "trolley_slide_braked": storm.sliding_wind_speed(
            crane,
            storm.trolley_hold(crane, loads, True, adhesion_factor),
            sliding_drag_area(crane, "trolley", hoisted_mass),
        ),
    }
