"""The gantry's portal: a rigid base on four unilateral corner supports, with a swaying girder.

Reduced model (docs/model.md, "The portal"). The structure's mass ``M`` is split in two lumps
that keep its centre of mass at ``cm_height``: a girder lump ``m_s = M h_cm / H`` at the girder
rail height ``H`` and a base lump ``M - m_s`` whose centre of mass then lies at ground-rail
level. The girder lump, with the trolley riding on it, sways against the frame's stiffness
along ``x`` and ``y`` (one mode each, tuned to the spec's sway frequencies); the base heaves
and rocks (``tilt_x`` about the ``y`` axis, top towards ``+x``; ``tilt_y`` about ``x``, top
towards ``+y``) on the four corner supports ``A1, A2, B1, B2`` (rail A at ``x = -span/2``, end 1
at ``y = -base/2``), each a spring-damper that pushes only, so a corner lifts off its rail.

Loads on the portal: its weight at the centre; the trolley's wheel loads where its wheels
stand on the girder; the trolley's horizontal force on the girder (its wind, the rope's pull
and its inertia, as the trolley model works them out: one-way coupling); the wind on the
structure at its centres of pressure (the share ``h_cp / H`` on the girder lump, the rest at
the base, so that the moment about the ground is kept); the gantry's end buffer at its height.
The ground rails' horizontal forces (brakes, clamps, drive) act at rail level and tip nothing.

SI units: m, rad, kg, N, N/m, N*m, s.
"""

from __future__ import annotations

from numba import njit

from cranesense.physics.trolley import contact_load

CORNER_SIGNS: tuple[tuple[float, float], ...] = ((-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0))
"""``(x, y)`` sign of each corner ``A1, A2, B1, B2`` (times ``span/2``, ``base/2``)."""

MARGIN_CAP = 100.0
"""Largest stability margin reported: a portal with no overturning load reads this [-]."""


@njit(cache=True, inline="always")
def corner_load(
    i: int,
    w: float,
    w_d: float,
    tilt_x: float,
    tilt_x_d: float,
    tilt_y: float,
    tilt_y_d: float,
    half_span: float,
    half_base: float,
    k: float,
    c: float,
) -> tuple[float, float]:
    """Load of corner ``i`` (``A1, A2, B1, B2``) [N] and its height above its rail [m]
    (negative while compressed)."""
    x = half_span if i >= 2 else -half_span  # CORNER_SIGNS, as arithmetic
    y = half_base if i % 2 == 1 else -half_base
    z = w - tilt_x * x - tilt_y * y
    z_d = w_d - tilt_x_d * x - tilt_y_d * y
    return contact_load(-z, -z_d, k, c), z


@njit(cache=True, inline="always")
def portal_accelerations(
    w: float,
    w_d: float,
    tilt_x: float,
    tilt_x_d: float,
    tilt_y: float,
    tilt_y_d: float,
    sway_x: float,
    sway_x_d: float,
    sway_y: float,
    sway_y_d: float,
    half_span: float,
    half_base: float,
    k: float,
    c: float,
    mass: float,
    inertia_x: float,
    inertia_y: float,
    girder_height: float,
    k_sx: float,
    c_sx: float,
    k_sy: float,
    c_sy: float,
    sway_mass: float,
    g: float,
    trolley_load: float,
    trolley_moment_x: float,
    trolley_moment_y: float,
    girder_force_x: float,
    girder_force_y: float,
    base_moment_y: float,
) -> tuple[float, float, float, float, float]:
    """Heave, tilt and sway accelerations of the portal.

    Parameters
    ----------
    w, tilt_x, tilt_y, sway_x, sway_y (and their ``_d`` rates)
        Base heave [m], tilts [rad], girder sway relative to the base [m].
    half_span, half_base
        Corner lever arms [m].
    k, c
        Stiffness [N/m] and damping [N*s/m] of one corner support.
    mass, inertia_x, inertia_y
        Structure mass [kg]; base rocking inertias about the ground-rail lines [kg*m^2].
    girder_height
        Height of the girder lump [m].
    k_sx, c_sx, k_sy, c_sy, sway_mass
        The sway modes' stiffness, damping and mass (girder lump and trolley).
    g
        Gravity [m/s^2].
    trolley_load, trolley_moment_x, trolley_moment_y
        Sum of the trolley's wheel loads on the girder [N] and its moments ``sum(x_i N_i)``,
        ``sum(y_i N_i)`` about the portal's centre [N*m].
    girder_force_x, girder_force_y
        Horizontal force on the girder lump apart from the frame's own, less the lump's mass
        times the base's acceleration along ``y`` [N].
    base_moment_y
        Moment of forces on the base about the ground line for ``tilt_y`` (buffer) [N*m].
    """
    q_w = -mass * g - trolley_load
    q_x = trolley_moment_x
    q_y = trolley_moment_y + base_moment_y
    for i in range(4):
        n, _ = corner_load(
            i, w, w_d, tilt_x, tilt_x_d, tilt_y, tilt_y_d, half_span, half_base, k, c
        )
        q_w += n
        q_x -= (half_span if i >= 2 else -half_span) * n
        q_y -= (half_base if i % 2 == 1 else -half_base) * n
    elastic_x, sway_x_dd = sway_mode(sway_x, sway_x_d, k_sx, c_sx, sway_mass, girder_force_x)
    elastic_y, sway_y_dd = sway_mode(sway_y, sway_y_d, k_sy, c_sy, sway_mass, girder_force_y)
    q_x += girder_height * elastic_x
    q_y += girder_height * elastic_y
    return q_w / mass, q_x / inertia_x, q_y / inertia_y, sway_x_dd, sway_y_dd


@njit(cache=True, inline="always")
def sway_mode(
    sway: float, sway_d: float, k: float, c: float, sway_mass: float, girder_force: float
) -> tuple[float, float]:
    """One sway mode along one axis: the frame's elastic force [N] (back on the girder lump,
    forward on the base at the girder's height) and the lump's acceleration relative to the
    base [m/s^2] under ``girder_force`` (see :func:`portal_accelerations`)."""
    elastic = k * sway + c * sway_d
    return elastic, (girder_force - elastic) / sway_mass


@njit(cache=True, inline="always")
def stability_margin(
    corners: tuple[float, float, float, float],
    half_span: float,
    half_base: float,
    weight: float,
    trolley_load: float,
    trolley_moment_x: float,
    trolley_moment_y: float,
) -> float:
    """Stabilising over overturning moment about the current tipping line [-].

    For each candidate line (rail A, rail B, end 1, end 2) the stabilising moment is that of
    the weights (structure at the centre, the trolley's wheel loads where they stand) about
    it; the supports resist the difference between it and the overturning moment, so the
    overturning moment is the stabilising one less the corner loads' moment about the line.
    The line with the lowest ratio is the current tipping line. At most :data:`MARGIN_CAP`.
    """
    total = weight + trolley_load
    na = corners[0] + corners[1]
    nb = corners[2] + corners[3]
    n1 = corners[0] + corners[2]
    n2 = corners[1] + corners[3]
    best = MARGIN_CAP
    for stab, resist in (
        (total * half_span - trolley_moment_x, 2.0 * half_span * na),  # about rail B
        (total * half_span + trolley_moment_x, 2.0 * half_span * nb),  # about rail A
        (total * half_base - trolley_moment_y, 2.0 * half_base * n1),  # about end 2
        (total * half_base + trolley_moment_y, 2.0 * half_base * n2),  # about end 1
    ):
        over = stab - resist
        if over * MARGIN_CAP > stab:
            best = min(best, stab / over)
    return best
