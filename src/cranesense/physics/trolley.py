"""The trolley on the girder rails: a rigid body on four unilateral wheel-rail contacts.

Coordinates (small motions about the seated position, SI units m, rad, N, N*m):
``w`` heave of the centre of mass, ``p`` pitch (front up positive), ``r`` roll (left up positive),
``s`` lateral slide along ``y`` relative to the girder rails. Wheel ``i`` sits at
``(X_i, Y_i)`` relative to the centre of mass, at rail-top level; its vertical displacement is
``z_i = w + X_i p + Y_i r``. With a rail lowered by ``settlement_i`` the contact compression is
``delta_i = -z_i - settlement_i`` and the wheel load ``N_i = max(0, k delta_i + c delta_i')``,
exactly zero once the wheel has left the rail. ``w = 0`` is the centre of mass of the trolley
standing on level rails with just-touching, unloaded contacts.

Wheels are ordered ``FL, FR, RL, RR``: front is +x, left is +y.
"""

from __future__ import annotations

import numpy as np
from numba import njit

WHEEL_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
"""Signs of the wheel positions (x, y) about the wheel-rectangle centre, in FL, FR, RL, RR order."""


def wheel_offsets(
    wheelbase: float, rail_gauge: float, cm_x: float, cm_y: float
) -> tuple[np.ndarray, np.ndarray]:
    """Wheel positions ``X_i, Y_i`` relative to the centre of mass [m]."""
    x = WHEEL_SIGNS[:, 0] * wheelbase / 2.0 - cm_x
    y = WHEEL_SIGNS[:, 1] * rail_gauge / 2.0 - cm_y
    return x, y


@njit(cache=True)
def contact_load(compression: float, compression_rate: float, k: float, c: float) -> float:
    """Unilateral wheel-rail contact force [N]: zero when separated, never pulling."""
    if compression <= 0.0:
        return 0.0
    n = k * compression + c * compression_rate
    return n if n > 0.0 else 0.0


MAX_RELAXATION = 250.0
"""Fastest relaxation of the lateral friction force [1/s]; keeps fast slides non-stiff."""


@njit(cache=True)
def dahl_rate(force: float, slide_rate: float, stiffness: float, limit: float) -> float:
    """Rate of the lateral wheel-rail friction force (Dahl model).

    Elastic with ``stiffness`` at small slides, saturating at ``limit`` (= mu * sum N) in
    sustained sliding; the trolley thus keeps a lateral offset after a slip. The relaxation
    rate ``stiffness * |slide_rate| / limit`` is capped at :data:`MAX_RELAXATION`, so that a
    fast slide on a low friction limit stays integrable with a fixed step; the force the
    rails apply is clipped to ``limit`` separately.
    """
    relaxation = stiffness * abs(slide_rate) / max(limit, 1.0)
    return stiffness * slide_rate - min(relaxation, MAX_RELAXATION) * force


@njit(cache=True)
def flange_force(s: float, s_d: float, clearance: float, k: float, c: float) -> float:
    """Lateral flange contact force on the trolley [N] beyond the free play."""
    if s > clearance:
        f = -k * (s - clearance) - c * s_d
        return f if f < 0.0 else 0.0
    if s < -clearance:
        f = -k * (s + clearance) - c * s_d
        return f if f > 0.0 else 0.0
    return 0.0


def bilateral_compliance(k: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Inverse of the 3x3 stiffness of the body on four bilateral springs, in ``(w, p, r)``."""
    jac = np.column_stack([np.ones(4), x, y])
    return np.linalg.inv(k * jac.T @ jac)


def static_wheel_loads(
    k: float,
    x: np.ndarray,
    y: np.ndarray,
    vertical_force: float,
    pitch_moment: float = 0.0,
    roll_moment: float = 0.0,
    settlement: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Static equilibrium on four unilateral springs.

    Parameters
    ----------
    k
        Stiffness per wheel [N/m].
    x, y
        Wheel positions relative to the centre of mass [m].
    vertical_force
        Downward load on the body [N] (weight plus the rope's vertical pull).
    pitch_moment, roll_moment
        Generalised moments about the centre of mass, front-up and left-up positive [N*m].
    settlement
        Per-wheel rail lowering [m].

    Returns
    -------
    loads, u
        The wheel loads [N] and the body position ``(w, p, r)``. Wheels that would pull are
        released one at a time (an active-set solve), so a trolley can stand on three wheels.
    """
    s = np.zeros(4) if settlement is None else np.asarray(settlement, dtype=float)
    q_ext = np.array([-vertical_force, pitch_moment, roll_moment])
    jac = np.column_stack([np.ones(4), x, y])
    tol = 1e-9 * (abs(vertical_force) / k + np.abs(s).max() + 1e-12)

    def equilibrium(active: np.ndarray) -> tuple[float, np.ndarray, np.ndarray] | None:
        """Energy, loads and position on the wheels ``active``, None where inconsistent."""
        j = jac[active]
        u, *_ = np.linalg.lstsq(k * j.T @ j, q_ext - k * j.T @ s[active], rcond=None)
        compression = -(jac @ u) - s
        if np.any(compression[active] < -tol) or np.any(compression[~active] > tol):
            return None
        residual = jac.T @ (k * np.where(active, compression, 0.0)) + q_ext
        if np.abs(residual).max() > 1e-6 * max(abs(vertical_force), 1.0):
            return None
        energy = 0.5 * k * np.sum(np.maximum(compression, 0.0) ** 2) - q_ext @ u
        return energy, np.maximum(k * compression, 0.0) * active, u

    # the energy is convex: standing on all four wheels, where that holds, is its minimum
    four = equilibrium(np.ones(4, dtype=bool))
    if four is not None:
        return four[1], four[2]
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    # otherwise try the 14 other contact sets and keep the consistent one of least potential
    # energy (unique except for a trolley rocking on a diagonal)
    for mask in range(1, 15):
        found = equilibrium(np.array([(mask >> i) & 1 == 1 for i in range(4)]))
        if found is not None and (best is None or found[0] < best[0] - 1e-9 * abs(found[0])):
            best = found
    if best is None:
        raise RuntimeError("no static equilibrium on the wheels: the trolley overturns")
    return best[1], best[2]
