"""The trolley's safe operating envelope: how far its wheels unload over wind and drive torque.

For each payload mass, mean wind speed and trolley wheel torque, a run like the paper's
hazardous case (torque ramped up over 3 s from rest while the mean wind rises to its value) is
simulated and the smallest wheel load over the run and the four wheels, as a fraction of its
nominal load, is kept. 1 means unchanged, 0.8 is the paper's alarm limit, 0 is lift-off.
SI units: m/s, N*m, kg, rad.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cranesense.physics.simulation import simulate_batch
from cranesense.scenario import Scenario, parse_scenario
from cranesense.spec import WHEELS, CraneSpec


def envelope_scenario(
    wind_speed: float,
    torque: float,
    payload_mass: float,
    direction: float = 0.0,
    duration: float = 10.0,
    turbulence: str = "paper",
    intensity: float = 0.1,
    seed: int = 0,
) -> Scenario:
    """The run behind one envelope point."""
    ramp = min(3.0, duration)
    return parse_scenario(
        {
            "name": f"envelope-{wind_speed:g}-{torque:g}-{payload_mass:g}",
            "duration": duration,
            "output_rate": 50.0,
            "seed": seed,
            "payload": {"mass": payload_mass, "rope_length": 12.0},
            "trolley": {"torque": [[0.0, 0.0], [ramp, torque]]},
            "wind": {
                "mean_speed": [[0.0, 0.34 * wind_speed], [ramp, wind_speed]],
                "direction": direction,
                "turbulence": turbulence,
                "intensity": intensity,
            },
        },
        source="envelope",
    )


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
            envelope_scenario(v, t, mass, direction, **scenario_options)  # type: ignore[arg-type]
            for v in winds
            for t in torq
        ]
        ratio[k] = min_wheel_load_ratio(simulate_batch(runs, crane)).reshape(winds.size, torq.size)
        if progress is not None:
            progress((k + 1) / masses.size)
    return Envelope(winds, torq, masses, direction, ratio)


def liftoff_wind_speed(
    crane: CraneSpec,
    torque: float,
    payload_mass: float,
    direction: float = 0.0,
    highest: float = 150.0,
    tolerance: float = 0.5,
    **scenario_options: object,
) -> float | None:
    """Lowest mean wind speed at which a wheel lifts (ratio reaches 0), by bisection.

    Returns None when no wheel lifts up to ``highest`` m/s.
    """

    def ratio(v: float) -> float:
        sc = envelope_scenario(v, torque, payload_mass, direction, **scenario_options)  # type: ignore[arg-type]
        return float(min_wheel_load_ratio(simulate_batch([sc], crane))[0])

    if ratio(highest) > 0.0:
        return None
    low, high = 0.0, highest
    while high - low > tolerance:
        mid = 0.5 * (low + high)
        if ratio(mid) > 0.0:
            low = mid
        else:
            high = mid
    return high
