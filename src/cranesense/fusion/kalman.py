"""A small linear Kalman filter: Joseph-form update, symmetrized covariance, innovation gate.

:class:`KalmanFilter` is the general form (the swing angle's constant-velocity model);
:class:`ScalarKalman` is the same arithmetic for one random-walk state in plain floats, fast
enough to run on every reading of every channel. Units are those of the filtered quantity.
"""

from __future__ import annotations

import math

import numpy as np


def random_walk_gain(q: float, r: float) -> float:
    """Steady-state gain of ``x' = x + w`` (variance ``q``), ``z = x + v`` (variance ``r``).

    The prior variance solves ``P = P r / (P + r) + q``: ``P = (q + sqrt(q^2 + 4 q r)) / 2``.
    """
    p = 0.5 * (q + math.sqrt(q * q + 4.0 * q * r))
    return p / (p + r)


def process_noise_for(gain: float, r: float) -> float:
    """Random-walk process variance whose steady-state gain is ``gain`` (inverse of above)."""
    return gain * gain * r / (1.0 - gain)


class KalmanFilter:
    """``x_k = F x_{k-1} + w`` (cov ``Q``), ``z = H x + v`` (cov ``R``).

    Parameters
    ----------
    F, H, Q, R
        Transition, measurement, process and measurement covariance matrices.
    x0, P0
        Initial state and covariance.
    """

    def __init__(
        self,
        F: np.ndarray,
        H: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        x0: np.ndarray,
        P0: np.ndarray,
    ) -> None:
        self.F = np.atleast_2d(np.asarray(F, dtype=float))
        self.H = np.atleast_2d(np.asarray(H, dtype=float))
        self.Q = np.atleast_2d(np.asarray(Q, dtype=float))
        self.R = np.atleast_2d(np.asarray(R, dtype=float))
        self.x = np.asarray(x0, dtype=float).reshape(-1).copy()
        self.P = np.atleast_2d(np.asarray(P0, dtype=float)).copy()
        self._eye = np.eye(self.x.size)

    def predict(self) -> None:
        self.x = self.F @ self.x
        p = self.F @ self.P @ self.F.T + self.Q
        self.P = 0.5 * (p + p.T)

    def update(self, z: np.ndarray | float, gate: float | None = None) -> bool:
        """Fold in a measurement; refuse it (return False) if its normalized innovation exceeds
        ``gate`` standard deviations (the state is then unchanged)."""
        z = np.atleast_1d(np.asarray(z, dtype=float))
        nu = z - self.H @ self.x
        s = self.H @ self.P @ self.H.T + self.R
        if gate is not None and float(nu @ np.linalg.solve(s, nu)) > gate * gate * nu.size:
            return False
        k = np.linalg.solve(s, self.H @ self.P).T
        self.x = self.x + k @ nu
        a = self._eye - k @ self.H
        # Joseph form stays positive definite under rounding, unlike (I - K H) P
        p = a @ self.P @ a.T + k @ self.R @ k.T
        self.P = 0.5 * (p + p.T)
        return True


class ScalarKalman:
    """One random-walk state: :class:`KalmanFilter` with 1x1 matrices, in floats.

    Parameters
    ----------
    q
        Process variance per :meth:`predict`.
    r
        Measurement variance.
    angle
        Wrap innovations to (-pi, pi] (a direction in radians).
    """

    __slots__ = ("angle", "p", "q", "r", "x")

    def __init__(self, q: float, r: float, x0: float = 0.0, p0: float = 1e12, angle: bool = False):
        self.q, self.r, self.x, self.p, self.angle = q, r, x0, p0, angle

    def predict(self, steps: float = 1.0) -> None:
        self.p += self.q * steps

    def innovation(self, z: float) -> tuple[float, float]:
        """``(nu, s)``: the innovation and its variance."""
        nu = z - self.x
        if self.angle:
            nu = (nu + math.pi) % (2.0 * math.pi) - math.pi
        return nu, self.p + self.r

    def update(self, z: float, gate: float | None = None) -> bool:
        nu, s = self.innovation(z)
        if gate is not None and nu * nu > gate * gate * s:
            return False
        k = self.p / s
        self.x += k * nu
        self.p = (1.0 - k) ** 2 * self.p + k * k * self.r
        return True

    def reset(self, x0: float, p0: float | None = None) -> None:
        self.x = x0
        self.p = self.r if p0 is None else p0


class ConstantVelocity:
    """Angle and rate with white acceleration: :class:`KalmanFilter` with ``F = [[1, dt],
    [0, 1]]``, ``H = [1, 0]``, written out in floats (Joseph form, symmetric by construction).

    Parameters
    ----------
    dt
        Step [s].
    qa
        White-acceleration spectral density [unit^2 / s^3].
    r
        Measurement variance.
    """

    __slots__ = ("dt", "p00", "p01", "p11", "q00", "q01", "q11", "r", "v", "x")

    def __init__(self, dt: float, qa: float, r: float) -> None:
        self.dt, self.r = dt, r
        self.q00, self.q01, self.q11 = qa * dt**3 / 3.0, qa * dt**2 / 2.0, qa * dt
        self.x = self.v = 0.0
        self.p00, self.p01, self.p11 = 1.0, 0.0, 1.0

    def predict(self) -> None:
        dt = self.dt
        self.x += self.v * dt
        self.p00 += 2.0 * dt * self.p01 + dt * dt * self.p11 + self.q00
        self.p01 += dt * self.p11 + self.q01
        self.p11 += self.q11

    def update(self, z: float, gate: float | None = None) -> bool:
        nu = z - self.x
        s = self.p00 + self.r
        if gate is not None and nu * nu > gate * gate * s:
            return False
        k0, k1 = self.p00 / s, self.p01 / s
        self.x += k0 * nu
        self.v += k1 * nu
        p00, p01, p11, r = self.p00, self.p01, self.p11, self.r
        self.p00 = (1.0 - k0) ** 2 * p00 + k0 * k0 * r
        self.p01 = (1.0 - k0) * (p01 - k1 * p00) + k0 * k1 * r
        self.p11 = k1 * k1 * p00 - 2.0 * k1 * p01 + p11 + k1 * k1 * r
        return True

    def reset(self, x0: float, v0: float = 0.0, p_rate: float = 0.01) -> None:
        self.x, self.v = x0, v0
        self.p00, self.p01, self.p11 = self.r, 0.0, p_rate

    @property
    def P(self) -> np.ndarray:
        return np.array([[self.p00, self.p01], [self.p01, self.p11]])
