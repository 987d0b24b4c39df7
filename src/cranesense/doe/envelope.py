"""The trolley's safe operating envelope: how far its wheels unload over wind and drive torque.

For each payload mass, mean wind speed and trolley wheel torque, a run like the paper's
hazardous case (:func:`cranesense.scenario.ramp_scenario`: torque ramped up over 3 s from rest
while the mean wind rises to its value) is
simulated and the smallest wheel load over the run and the four wheels, as a fraction of its
nominal load, is kept. 1 means unchanged, 0.8 is the paper's alarm limit, 0 is lift-off. The
runs are on rails without ends (:func:`~cranesense.physics.simulation.on_open_rails`): the
envelope is about wind and torque, not where the carriage started; the wind at which the
trolley slides along its girder is marked apart (``cranesense envelope``).
SI units: m/s, N*m, kg, rad.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cranesense.physics.simulation import RunResult, on_open_rails, simulate_batch
from cranesense.scenario import ramp_scenario
from cranesense.spec import WHEELS, CraneSpec


def min_wheel_load_ratio(results: Sequence) -> np.ndarray:
    """Smallest ``N_i / N0_i`` over time and wheels, per run."""
    out = []
    for r in results:
        nominal = np.array([r.nominal_wheel_load[w] for w in WHEELS])
        out.append(float(np.min(r.wheel_loads() / nominal)))
    return np.array(out)


@dataclass(frozen=True)
class Envelope:
    """Minimum wheel-load ratio on a grid: ``ratio[load, wind, torque]``."""

    wind_speeds: np.ndarray
    torques: np.ndarray
    payload_masses: np.ndarray
    direction: float
    ratio: np.ndarray

    def to_json(self) -> dict:
        return {
            "wind_speeds": self.wind_speeds.tolist(),
            "torques": self.torques.tolist(),
            "payload_masses": self.payload_masses.tolist(),
            "direction": self.direction,
            "min_wheel_load_ratio": self.ratio.tolist(),
        }


def operating_envelope(
    crane: CraneSpec,
    wind_speeds: Sequence[float],
    torques: Sequence[float],
    payload_masses: Sequence[float] = (0.0, 20000.0),
    direction: float = 0.0,
    progress: Callable[[float], None] | None = None,
    **scenario_options: object,
) -> Envelope:
    """Simulate the grid (one batch per payload mass)."""
    winds = np.asarray(wind_speeds, dtype=float)
    torq = np.asarray(torques, dtype=float)
    masses = np.asarray(payload_masses, dtype=float)
    ratio = np.empty((masses.size, winds.size, torq.size))
    for k, mass in enumerate(masses):
        runs = [
            ramp_scenario(v, t, mass, direction, **scenario_options)  # type: ignore[arg-type]
            for v in winds
            for t in torq
        ]
        ratio[k] = min_wheel_load_ratio(simulate_batch(runs, on_open_rails(crane))).reshape(
            winds.size, torq.size
        )
        if progress is not None:
            progress((k + 1) / masses.size)
    return Envelope(winds, torq, masses, direction, ratio)


def wind_sweep(
    crane: CraneSpec,
    wind_speeds: Sequence[float],
    torque: float,
    payload_mass: float,
    direction: float = 0.0,
    **scenario_options: object,
) -> np.ndarray:
    """Minimum wheel-load ratio along a line of mean wind speeds at one torque and load."""
    runs = [
        ramp_scenario(v, torque, payload_mass, direction, **scenario_options)  # type: ignore[arg-type]
        for v in wind_speeds
    ]
    return min_wheel_load_ratio(simulate_batch(runs, on_open_rails(crane)))


def liftoff_wind_speed(
    crane: CraneSpec,
    torque: float,
    payload_mass: float,
    direction: float = 0.0,
    highest: float = 150.0,
    step: float = 5.0,
    tolerance: float = 0.5,
    **scenario_options: object,
) -> float | None:
    """Lowest mean wind speed at which a wheel lifts (ratio reaches 0).

    The response is not monotonic once the trolley slides into its flanges, so the speeds are
    scanned every ``step`` m/s and the first bracket is refined by bisection. Returns None
    when no wheel lifts up to ``highest`` m/s.
    """
    speeds = np.arange(step, highest + 0.5 * step, step)
    ratios = wind_sweep(crane, speeds, torque, payload_mass, direction, **scenario_options)
    lifted = np.nonzero(ratios <= 0.0)[0]
    if lifted.size == 0:
        return None
    high = float(speeds[lifted[0]])
    low = high - step

    def ratio(v: float) -> float:
        return float(wind_sweep(crane, [v], torque, payload_mass, direction, **scenario_options)[0])

    while high - low > tolerance:
        mid = 0.5 * (low + high)
        if ratio(mid) > 0.0:
            low = mid
        else:
            high = mid
    return high


def onset_wind_speeds(
    crane: CraneSpec,
    directions: Sequence[float],
    upper: Sequence[float],
    torque: float,
    payload_mass: float,
    unsafe: Callable[[RunResult], bool],
    step: float = 4.0,
    tolerance: float = 0.5,
    **scenario_options: object,
) -> np.ndarray:
    """Lowest mean wind speed per direction at which a run is ``unsafe``, up to ``upper``.

    One run like :func:`operating_envelope`'s per (direction, speed): the speeds ``step``,
    ``2 step``, ... below each direction's ``upper`` [m/s] and ``upper`` itself are simulated in
    one batch, and the first unsafe bracket is refined by bisection to ``tolerance``, all
    directions in one batch per halving. As in :func:`liftoff_wind_speed` the response need
    not be monotonic, so this is the first onset on the scan. ``inf`` where no run up to
    ``upper`` is unsafe (or ``upper`` is not positive and finite). ``unsafe`` judges one run
    (the caller's criteria: ``doe`` does not judge). SI units: rad, m/s, N*m, kg.
    """
    theta = np.asarray(directions, dtype=float)
    top = np.asarray(upper, dtype=float)
    if theta.shape != top.shape or theta.ndim != 1:
        raise ValueError("directions and upper must be 1-D and of the same length")
    if not (step > 0.0 and tolerance > 0.0):
        raise ValueError("step and tolerance must be positive")

    def judge(pairs: list[tuple[int, float]]) -> list[bool]:
        runs = [
            ramp_scenario(v, torque, payload_mass, float(theta[i]), **scenario_options)  # type: ignore[arg-type]
            for i, v in pairs
        ]
        return [bool(unsafe(r)) for r in simulate_batch(runs, on_open_rails(crane))] if runs else []

    pairs: list[tuple[int, float]] = []
    for i, t in enumerate(top):
        if not (np.isfinite(t) and t > 0.0):
            continue
        speeds = np.arange(step, t, step)
        pairs += [(i, float(v)) for v in speeds if v < t - 1e-9] + [(i, float(t))]
    onset = np.full(theta.size, np.inf)
    low = np.zeros(theta.size)
    for (i, v), bad in zip(pairs, judge(pairs), strict=True):
        if bad and not np.isfinite(onset[i]):
            onset[i] = v
        elif not bad and not np.isfinite(onset[i]):
            low[i] = v
    while True:
        active = [
            i for i in range(theta.size) if np.isfinite(onset[i]) and onset[i] - low[i] > tolerance
        ]
        if not active:
            return onset
        mids = [(i, 0.5 * (low[i] + onset[i])) for i in active]
        for (i, v), bad in zip(mids, judge(mids), strict=True):
            if bad:
                onset[i] = v
            else:
                low[i] = v
