"""Swing of the hoisted load coupled both ways to the trolley and gantry carriages.

The load is a point mass ``m`` on a rope of length ``l(t)`` hanging from the sheave, which moves
with the trolley (``x``, along the girder) and the gantry (``y``, along the ground rails). The
load sits at ``(x + l sin(th) cos(ph), y + l sin(ph), -l cos(th) cos(ph))``. SI units: m, kg,
N, rad, s.

Three variants of the swing equations share one interface (``variant``):

``0`` exact
    Euler-Lagrange equations of the spherical pendulum with a moving suspension point.
``1`` linear
    Small-angle form (paper eqs. 6-7): ``l th'' + 2 l' th' + g th = -x'' + Fx/m``.
``2`` cubic
    The exact equations with sin and cos replaced by their third-order Taylor polynomials
    (the paper's perturbation idea, eqs. 12-15, derived again here).

The carriages are driven by forces, not by prescribed accelerations: the rope tension
``T`` pulls the sheave towards the load, and ``T`` itself depends on the carriage
accelerations. Eliminating ``T`` with the load's radial Newton equation leaves a 2x2 linear
system in ``(x'', y'')``; the swing accelerations then follow directly.
"""

from __future__ import annotations

import math

from numba import njit

EXACT, LINEAR, CUBIC = 0, 1, 2
SWING_VARIANTS = {"exact": EXACT, "linear": LINEAR, "cubic": CUBIC}


@njit(cache=True)
def _sin_cos(angle: float, variant: int) -> tuple[float, float]:
    if variant == CUBIC:
        a2 = angle * angle
        return angle - angle * a2 / 6.0, 1.0 - 0.5 * a2
    return math.sin(angle), math.cos(angle)


@njit(cache=True, inline="always")
def swing_trig(th: float, ph: float, variant: int) -> tuple[float, float, float, float]:
    """``sin th, cos th, sin ph, cos ph`` as ``variant`` takes them (``LINEAR`` uses none).

    The functions below that take these four do so to share them within one evaluation of
    the model; each has a form that takes the angles instead.
    """
    s_th, c_th = _sin_cos(th, variant)
    s_ph, c_ph = _sin_cos(ph, variant)
    return s_th, c_th, s_ph, c_ph


@njit(cache=True, inline="always")
def rope_direction_trig(
    th: float, ph: float, s_th: float, c_th: float, s_ph: float, c_ph: float, variant: int
) -> tuple[float, float, float]:
    """:func:`rope_direction` from the angles' :func:`swing_trig`."""
    if variant == LINEAR:
        return th, ph, -1.0
    return s_th * c_ph, s_ph, -c_th * c_ph


@njit(cache=True)
def rope_direction(th: float, ph: float, variant: int) -> tuple[float, float, float]:
    """Unit vector from the sheave to the load (the pull of the rope on the trolley)."""
    if variant == LINEAR:
        return th, ph, -1.0
    s_th, c_th, s_ph, c_ph = swing_trig(th, ph, variant)
    return rope_direction_trig(th, ph, s_th, c_th, s_ph, c_ph, variant)


@njit(cache=True, inline="always")
def swing_accelerations_trig(
    th: float,
    th_d: float,
    ph: float,
    ph_d: float,
    l: float,
    l_d: float,
    l_dd: float,
    m: float,
    g: float,
    fpx: float,
    fpy: float,
    fpz: float,
    trolley_mass: float,
    lateral_mass: float,
    fx: float,
    fy: float,
    x_free: bool,
    y_free: bool,
    variant: int,
    s_th: float,
    c_th: float,
    s_ph: float,
    c_ph: float,
) -> tuple[float, float, float, float, float]:
    """:func:`swing_accelerations` from the angles' :func:`swing_trig`."""
    ex, ey, ez = rope_direction_trig(th, ph, s_th, c_th, s_ph, c_ph, variant)
    if variant == LINEAR:
        # small-angle tension: the load's weight plus its vertical inertia
        t0 = m * (g - l_dd) - fpz
        a11 = trolley_mass
        a22 = lateral_mass
        a12 = 0.0
        tx = 0.0
        ty = 0.0
    else:
        # tension with the carriage accelerations taken out: T = t0 - m (x'' ex + y'' ey)
        t0 = m * (g * c_th * c_ph - l_dd + l * (c_ph * c_ph * th_d * th_d + ph_d * ph_d)) + (
            fpx * ex + fpy * ey + fpz * ez
        )
        a11 = trolley_mass + m * ex * ex
        a22 = lateral_mass + m * ey * ey
        a12 = m * ex * ey
        tx = ex
        ty = ey
    b1 = fx + ex * t0
    b2 = fy + ey * t0
    if x_free and y_free:
        det = a11 * a22 - a12 * a12
        x_dd = (b1 * a22 - a12 * b2) / det
        y_dd = (a11 * b2 - a12 * b1) / det
    elif x_free:
        x_dd = b1 / a11
        y_dd = 0.0
    elif y_free:
        x_dd = 0.0
        y_dd = b2 / a22
    else:
        x_dd = 0.0
        y_dd = 0.0
    tension = t0 - m * (x_dd * tx + y_dd * ty)

    inv_m = 1.0 / m if m > 0.0 else 0.0
    if variant == LINEAR:
        th_dd = (-x_dd + fpx * inv_m - 2.0 * l_d * th_d - g * th) / l
        ph_dd = (-y_dd + fpy * inv_m - 2.0 * l_d * ph_d - g * ph) / l
    else:
        th_dd = (
            (fpx * c_th + fpz * s_th) * inv_m
            - 2.0 * l_d * c_ph * th_d
            + 2.0 * l * s_ph * ph_d * th_d
            - g * s_th
            - x_dd * c_th
        ) / (l * c_ph)
        ph_dd = (
            (-fpx * s_th * s_ph + fpy * c_ph + fpz * c_th * s_ph) * inv_m
            - 2.0 * l_d * ph_d
            - l * s_ph * c_ph * th_d * th_d
            - g * c_th * s_ph
            + x_dd * s_th * s_ph
            - y_dd * c_ph
        ) / l
    return x_dd, y_dd, th_dd, ph_dd, tension


@njit(cache=True)
def swing_accelerations(
    th: float,
    th_d: float,
    ph: float,
    ph_d: float,
    l: float,
    l_d: float,
    l_dd: float,
    m: float,
    g: float,
    fpx: float,
    fpy: float,
    fpz: float,
    trolley_mass: float,
    lateral_mass: float,
    fx: float,
    fy: float,
    x_free: bool,
    y_free: bool,
    variant: int,
) -> tuple[float, float, float, float, float]:
    """Carriage and swing accelerations and the rope tension.

    Parameters
    ----------
    th, th_d, ph, ph_d
        Swing angles and rates.
    l, l_d, l_dd
        Rope length, rate (positive pays out) and its rate of change.
    m, g
        Load mass and gravity.
    fpx, fpy, fpz
        External force on the load other than gravity (wind).
    trolley_mass, lateral_mass
        Mass moving along ``x`` (trolley) and along ``y`` (trolley and gantry).
    fx, fy
        External forces on the carriages along ``x`` and ``y`` (drive, resistance, wind).
    x_free, y_free
        False where a brake holds that carriage (its acceleration is then zero).
    variant
        ``EXACT``, ``LINEAR`` or ``CUBIC``.

    Returns
    -------
    x_dd, y_dd, th_dd, ph_dd, tension
    """
    s_th, c_th, s_ph, c_ph = swing_trig(th, ph, variant)
    return swing_accelerations_trig(
        th, th_d, ph, ph_d, l, l_d, l_dd, m, g, fpx, fpy, fpz, trolley_mass, lateral_mass,
        fx, fy, x_free, y_free, variant, s_th, c_th, s_ph, c_ph,
    )  # fmt: skip


@njit(cache=True, inline="always")
def carriage_inertia(
    th: float, ph: float, m: float, trolley_mass: float, lateral_mass: float, variant: int
) -> tuple[float, float, float]:
    """The carriages' coupled inertia ``a11, a12, a22`` of :func:`swing_accelerations` [kg]:
    a force ``(Fx, Fy)`` on the carriages changes their accelerations by ``A^-1 (Fx, Fy)``."""
    ex, ey, _ = rope_direction(th, ph, variant)
    return carriage_inertia_dir(ex, ey, m, trolley_mass, lateral_mass, variant)


@njit(cache=True, inline="always")
def carriage_inertia_dir(
    ex: float, ey: float, m: float, trolley_mass: float, lateral_mass: float, variant: int
) -> tuple[float, float, float]:
    """:func:`carriage_inertia` from the rope's direction (:func:`rope_direction`)."""
    if variant == LINEAR:
        return trolley_mass, 0.0, lateral_mass
    return trolley_mass + m * ex * ex, m * ex * ey, lateral_mass + m * ey * ey


@njit(cache=True)
def load_velocity(
    x_d: float, y_d: float, th: float, th_d: float, ph: float, ph_d: float, l: float, l_d: float
) -> tuple[float, float, float]:
    """Velocity of the load in the inertial frame (exact kinematics)."""
    return load_velocity_trig(
        x_d, y_d, math.sin(th), math.cos(th), th_d, math.sin(ph), math.cos(ph), ph_d, l, l_d
    )


@njit(cache=True, inline="always")
def load_velocity_trig(
    x_d: float,
    y_d: float,
    s_th: float,
    c_th: float,
    th_d: float,
    s_ph: float,
    c_ph: float,
    ph_d: float,
    l: float,
    l_d: float,
) -> tuple[float, float, float]:
    """:func:`load_velocity` from the exact sines and cosines of the swing angles."""
    vx = x_d + l_d * s_th * c_ph + l * (c_th * c_ph * th_d - s_th * s_ph * ph_d)
    vy = y_d + l_d * s_ph + l * c_ph * ph_d
    vz = -l_d * c_th * c_ph + l * (s_th * c_ph * th_d + c_th * s_ph * ph_d)
    return vx, vy, vz
