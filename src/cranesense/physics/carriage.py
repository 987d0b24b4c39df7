"""Travel along the rails: brakes that hold up to their friction, then slip; end buffers.

A braked carriage sticks (Karnopp's model, 1985): while it stands and the force its brakes
must give to keep it standing stays within their static hold, it stands; a carriage that has
come to rest within ``STICK_SPEED`` is brought to rest in ``STICK_TIME``. Beyond the hold it
slides against a friction that falls from the static hold to the kinetic friction as the
sliding speed grows past the Stribeck speed (the Stribeck curve of the LuGre model, Canudas de
Wit et al. 1995). The gantry's rail clamps and storm pin add to its hold; the pin shears in
``PIN_SHEAR_TIME`` once the load reaches its design force.

An end buffer sits at each end of the travel range: a spring-damper compressed by the distance
the carriage has passed the end, pushing only; beyond its stroke it is solid and the end stop
behind it takes over. SI units: m, m/s, m/s^2, kg, N, N/m, N*s/m, s.
"""

from __future__ import annotations

import math

from numba import njit

STRIBECK_SPEED = 0.01
"""Sliding speed over which the hold falls from static to kinetic friction [m/s]."""
STICK_SPEED = 1.0e-3
"""A braked carriage slower than this sticks where its brakes can hold it [m/s]."""
STICK_TIME = 0.01
"""Time constant in which a sticking carriage comes to rest [s]."""
PIN_SHEAR_TIME = 0.01
"""Time a storm pin takes to shear once the load has reached its design force [s]."""


@njit(cache=True, inline="always")
def friction_limit(hold: float, slide: float, speed: float) -> float:
    """Friction force the brakes give at ``speed``: ``hold`` at rest, ``slide`` when sliding."""
    r = speed / STRIBECK_SPEED
    return slide + (hold - slide) * math.exp(-r * r)


@njit(cache=True)
def brake_forces(
    x_dd: float,
    y_dd: float,
    vx: float,
    vy: float,
    a11: float,
    a12: float,
    a22: float,
    hold_x: float,
    slide_x: float,
    hold_y: float,
    slide_y: float,
) -> tuple[float, float, bool, bool]:
    """Brake forces on the trolley (along x) and the gantry (along y), and which slip.

    Parameters
    ----------
    x_dd, y_dd
        The carriages' accelerations without brakes [m/s^2].
    vx, vy
        Their speeds [m/s].
    a11, a12, a22
        The carriages' coupled inertia: forces ``(Fx, Fy)`` change the accelerations by
        ``A^-1 (Fx, Fy)`` with ``A = [[a11, a12], [a12, a22]]`` [kg].
    hold_x, slide_x, hold_y, slide_y
        Static hold and kinetic friction of each carriage's brakes [N]; 0: no brake.

    Returns
    -------
    fx, fy, slip_x, slip_y
        Brake forces [N] and whether each braked carriage slides (or breaks away).
    """
    det = a11 * a22 - a12 * a12
    stick_x = hold_x > 0.0 and abs(vx) < STICK_SPEED
    stick_y = hold_y > 0.0 and abs(vy) < STICK_SPEED
    fx = 0.0
    fy = 0.0
    if hold_x > 0.0 and not stick_x:
        fx = -math.copysign(friction_limit(hold_x, slide_x, vx), vx)
    if hold_y > 0.0 and not stick_y:
        fy = -math.copysign(friction_limit(hold_y, slide_y, vy), vy)
    dx = -vx / STICK_TIME - x_dd  # acceleration a sticking carriage's brakes must add
    dy = -vy / STICK_TIME - y_dd
    for _ in range(2):
        if stick_x and stick_y:
            fx = a11 * dx + a12 * dy
            fy = a12 * dx + a22 * dy
        elif stick_x:
            fx = (dx * det + a12 * fy) / a22
        elif stick_y:
            fy = (dy * det + a12 * fx) / a11
        broke = False
        if stick_x and abs(fx) > hold_x:
            fx, stick_x, broke = math.copysign(hold_x, fx), False, True
        if stick_y and abs(fy) > hold_y:
            fy, stick_y, broke = math.copysign(hold_y, fy), False, True
        if not broke:
            break
    return fx, fy, hold_x > 0.0 and not stick_x, hold_y > 0.0 and not stick_y


@njit(cache=True, inline="always")
def buffer_force(
    position: float,
    speed: float,
    low: float,
    high: float,
    k: float,
    c: float,
    stroke: float,
    k_stop: float,
    c_stop: float,
) -> tuple[float, float]:
    """End-buffer force on the carriage along its rails [N] and the buffer's compression [m].

    The buffers' faces are at ``low`` and ``high``; the force pushes the carriage back inside
    and never pulls. Past ``stroke`` the end stop (``k_stop``, ``c_stop``) acts as well.
    """
    if position > high:
        d, d_rate, sign = position - high, speed, -1.0
    elif position < low:
        d, d_rate, sign = low - position, -speed, 1.0
    else:
        return 0.0, 0.0
    f = k * d + c * d_rate
    if d > stroke:
        f += k_stop * (d - stroke) + c_stop * d_rate
    if f < 0.0:
        f = 0.0
    return sign * f, d
