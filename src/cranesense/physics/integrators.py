"""Time integration of the reduced-order model.

:class:`RK4` is the production path: fixed-step fourth-order Runge-Kutta compiled with numba,
looping over a batch of scenarios. :class:`ScipyReference` integrates one scenario with an
adaptive high-order method (``scipy.integrate.solve_ivp``) as the accuracy reference.
Times in s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from cranesense.physics.model import NCHANNEL, NSTATE, evaluate


@njit(cache=True)
def rk4_batch(
    y0: np.ndarray,
    params: np.ndarray,
    inputs: np.ndarray,
    dt_in: float,
    dt: float,
    n_steps: int,
    record_every: int,
    out: np.ndarray,
    failed_at: np.ndarray,
) -> None:
    """Integrate every scenario of a batch; write samples every ``record_every`` steps.

    ``out`` has shape ``(batch, n_steps // record_every + 1, NCHANNEL)``. A scenario whose
    state stops being finite keeps NaN from there on and ``failed_at`` holds the step.
    """
    n_rec = out.shape[1]
    for b in range(y0.shape[0]):
        p = params[b]
        u = inputs[b]
        y = y0[b].copy()
        k1 = np.empty(NSTATE)
        k2 = np.empty(NSTATE)
        k3 = np.empty(NSTATE)
        k4 = np.empty(NSTATE)
        tmp = np.empty(NSTATE)
        ch = np.empty(NCHANNEL)
        failed_at[b] = -1
        evaluate(0.0, y, p, u, dt_in, k1, ch, True)
        out[b, 0, :] = ch
        rec = 1
        for n in range(n_steps):
            t = n * dt
            evaluate(t, y, p, u, dt_in, k1, ch, False)
            for j in range(NSTATE):
                tmp[j] = y[j] + 0.5 * dt * k1[j]
            evaluate(t + 0.5 * dt, tmp, p, u, dt_in, k2, ch, False)
            for j in range(NSTATE):
                tmp[j] = y[j] + 0.5 * dt * k2[j]
            evaluate(t + 0.5 * dt, tmp, p, u, dt_in, k3, ch, False)
            for j in range(NSTATE):
                tmp[j] = y[j] + dt * k3[j]
            evaluate(t + dt, tmp, p, u, dt_in, k4, ch, False)
            finite = True
            for j in range(NSTATE):
                y[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
                if not np.isfinite(y[j]):
                    finite = False
            if not finite:
                failed_at[b] = n + 1
                for r in range(rec, n_rec):
                    out[b, r, :] = np.nan
                break
            if (n + 1) % record_every == 0 and rec < n_rec:
                evaluate(t + dt, y, p, u, dt_in, k1, ch, True)
                out[b, rec, :] = ch
                rec += 1


@njit(cache=True)
def _rhs(t: float, y: np.ndarray, p: np.ndarray, u: np.ndarray, dt_in: float) -> np.ndarray:
    dy = np.empty(NSTATE)
    ch = np.empty(NCHANNEL)
    evaluate(t, y, p, u, dt_in, dy, ch, False)
    return dy


@njit(cache=True)
def _channels(t: float, y: np.ndarray, p: np.ndarray, u: np.ndarray, dt_in: float) -> np.ndarray:
    dy = np.empty(NSTATE)
    ch = np.empty(NCHANNEL)
    evaluate(t, y, p, u, dt_in, dy, ch, True)
    return ch


@dataclass(frozen=True)
class RK4:
    """Fixed-step RK4 over a batch of scenarios.

    Parameters
    ----------
    dt
        Largest step [s]; it is shortened so that output samples fall on steps.
    """

    dt: float = 0.002

    def __post_init__(self) -> None:
        if not (0 < self.dt <= 0.02):
            raise ValueError(f"RK4 dt must be in (0, 0.02] s, got {self.dt}")

    def steps(self, duration: float, output_rate: float) -> tuple[float, int, int]:
        """Step, number of steps and steps per output sample for a run."""
        interval = 1.0 / output_rate
        per_sample = max(1, int(np.ceil(interval / self.dt - 1e-9)))
        dt = interval / per_sample
        n_samples = int(np.floor(duration * output_rate + 1e-9))
        return dt, n_samples * per_sample, per_sample

    def integrate(
        self,
        y0: np.ndarray,
        params: np.ndarray,
        inputs: np.ndarray,
        dt_in: float,
        duration: float,
        output_rate: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``(batch, n, NCHANNEL)`` and the failed step per scenario (-1 if none)."""
        dt, n_steps, every = self.steps(duration, output_rate)
        out = np.empty((y0.shape[0], n_steps // every + 1, NCHANNEL))
        failed = np.empty(y0.shape[0], dtype=np.int64)
        rk4_batch(y0, params, inputs, dt_in, dt, n_steps, every, out, failed)
        return out, failed


@dataclass(frozen=True)
class ScipyReference:
    """Adaptive reference integration of one scenario at a time with ``solve_ivp``."""

    method: str = "DOP853"
    rtol: float = 1e-9
    atol: float = 1e-11
    max_step: float = 0.002

    def integrate(
        self,
        y0: np.ndarray,
        params: np.ndarray,
        inputs: np.ndarray,
        dt_in: float,
        duration: float,
        output_rate: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        n = int(np.floor(duration * output_rate + 1e-9)) + 1
        t_eval = np.arange(n) / output_rate
        out = np.full((y0.shape[0], n, NCHANNEL), np.nan)
        failed = np.full(y0.shape[0], -1, dtype=np.int64)
        for b in range(y0.shape[0]):
            p, u = params[b], inputs[b]
            sol = solve_ivp(
                lambda t, y, p=p, u=u: _rhs(t, y, p, u, dt_in),
                (0.0, t_eval[-1]),
                y0[b],
                method=self.method,
                t_eval=t_eval,
                rtol=self.rtol,
                atol=self.atol,
                max_step=self.max_step,
            )
            if not sol.success:
                failed[b] = sol.t.size
            for k in range(sol.t.size):
                out[b, k] = _channels(sol.t[k], sol.y[:, k], p, u, dt_in)
        return out, failed
