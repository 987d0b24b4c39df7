"""Time integration of the reduced-order model.

:class:`RK4` is the production path: fixed-step fourth-order Runge-Kutta compiled with numba,
looping over a batch of scenarios. :class:`ScipyReference` integrates one scenario at a time
with an adaptive high-order method (``scipy.integrate.solve_ivp``) as the accuracy reference.
Times in s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from cranesense.physics.model import NCHANNEL, NSTATE, evaluate, evaluate_into

Progress = Callable[[float], None]


@njit(cache=True)
def rk4_batch(
    y: np.ndarray,
    params: np.ndarray,
    inputs: np.ndarray,
    dt_in: float,
    t0: float,
    dt: float,
    n_steps: int,
    record_every: int,
    out: np.ndarray,
    rec0: int,
    record_start: bool,
    failed_at: np.ndarray,
) -> None:
    """Advance every scenario of a batch by ``n_steps`` from ``t0``, in place in ``y``.

    ``out`` is ``(batch, NCHANNEL, samples)``, channels first: the sample after ``k *
    record_every`` steps goes to ``out[b, :, rec0 + k]``, and with ``record_start`` the state
    at ``t0`` to ``out[b, :, rec0]``. A scenario whose state stops being finite gets NaN
    samples from there on and ``failed_at`` holds the time; scenarios with
    ``failed_at >= 0`` on entry are skipped.
    """
    k1 = np.empty(NSTATE)
    k2 = np.empty(NSTATE)
    k3 = np.empty(NSTATE)
    k4 = np.empty(NSTATE)
    tmp = np.empty(NSTATE)
    ch = np.empty(NCHANNEL)
    loads = np.empty(4)
    n_rec = n_steps // record_every
    for b in range(y.shape[0]):
        if failed_at[b] >= 0.0:
            out[b, :, rec0 + 1 : rec0 + 1 + n_rec] = np.nan
            continue
        p = params[b]
        u = inputs[b]
        yb = y[b]
        ob = out[b]
        if record_start:
            evaluate_into(t0, yb, p, u, dt_in, k1, ch, True, loads)
            for c in range(NCHANNEL):
                ob[c, rec0] = ch[c]
        rec = rec0 + 1
        # a sample's evaluation gives the next step's first stage where it is at the same time
        # (t + dt and t0 + (n + 1) dt may differ in the last bit)
        have_k1 = False
        for n in range(n_steps):
            t = t0 + n * dt
            if not have_k1:
                evaluate_into(t, yb, p, u, dt_in, k1, ch, False, loads)
            have_k1 = False
            for j in range(NSTATE):
                tmp[j] = yb[j] + 0.5 * dt * k1[j]
            evaluate_into(t + 0.5 * dt, tmp, p, u, dt_in, k2, ch, False, loads)
            for j in range(NSTATE):
                tmp[j] = yb[j] + 0.5 * dt * k2[j]
            evaluate_into(t + 0.5 * dt, tmp, p, u, dt_in, k3, ch, False, loads)
            for j in range(NSTATE):
                tmp[j] = yb[j] + dt * k3[j]
            evaluate_into(t + dt, tmp, p, u, dt_in, k4, ch, False, loads)
            finite = True
            for j in range(NSTATE):
                yb[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
                if not np.isfinite(yb[j]):
                    finite = False
            if not finite:
                failed_at[b] = t + dt
                ob[:, rec : rec0 + 1 + n_rec] = np.nan
                break
            if (n + 1) % record_every == 0:
                evaluate_into(t + dt, yb, p, u, dt_in, k1, ch, True, loads)
                have_k1 = t + dt == t0 + (n + 1) * dt
                for c in range(NCHANNEL):
                    ob[c, rec] = ch[c]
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


def _n_samples(duration: float, output_rate: float) -> int:
    return int(np.floor(duration * output_rate + 1e-9))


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

    def steps(self, output_rate: float) -> tuple[float, int]:
        """The step actually used and the number of steps per output sample."""
        interval = 1.0 / output_rate
        per_sample = max(1, int(np.ceil(interval / self.dt - 1e-9)))
        return interval / per_sample, per_sample

    def integrate(
        self,
        y0: np.ndarray,
        params: np.ndarray,
        inputs: np.ndarray,
        dt_in: float,
        duration: float,
        output_rate: float,
        progress: Progress | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``(batch, n + 1, NCHANNEL)`` and the failure time per scenario (-1: none).

        ``progress`` is called with the fraction done after each chunk of simulated time.
        """
        dt, every = self.steps(output_rate)
        batch = y0.shape[0]
        n_rec = _n_samples(duration, output_rate)
        # channels first: each channel of a run is then one contiguous row
        out = np.empty((batch, NCHANNEL, n_rec + 1))
        failed = np.full(batch, -1.0)
        y = y0.copy()
        rk4_batch(y, params, inputs, dt_in, 0.0, dt, 0, every, out, 0, True, failed)
        chunk = max(1, int(10.0 * output_rate))  # about 10 s of simulated time
        done = 0
        while done < n_rec:
            k = min(chunk, n_rec - done)
            t0 = done * every * dt
            rk4_batch(y, params, inputs, dt_in, t0, dt, k * every, every, out, done, False, failed)
            done += k
            if progress is not None:
                progress(done / n_rec)
        return out.transpose(0, 2, 1), failed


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
        progress: Progress | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``(batch, n + 1, NCHANNEL)`` and the failure time per scenario (-1: none)."""
        n = _n_samples(duration, output_rate) + 1
        t_eval = np.arange(n) / output_rate
        out = np.full((y0.shape[0], n, NCHANNEL), np.nan)
        failed = np.full(y0.shape[0], -1.0)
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
                failed[b] = sol.t[-1] if sol.t.size else 0.0
            for k in range(sol.t.size):
                out[b, k] = _channels(sol.t[k], sol.y[:, k], p, u, dt_in)
            if progress is not None:
                progress((b + 1) / y0.shape[0])
        return out, failed
