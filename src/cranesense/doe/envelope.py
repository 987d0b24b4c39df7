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

from cranesense.physics.simulation import on_open_rails, simulate_batch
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
