"""The plant: the real crane the service watches, emulated by the physics.

For now the plant is the reduced-order model run on a scenario (faults such as track
settlement come with the scenario); its channels are what ideal sensors would read.
"""

from __future__ import annotations

import numpy as np

from cranesense.physics.simulation import payload_mass, simulate
from cranesense.spec import CraneSpec, Scenario, load_crane


def plant_channels(scenario: Scenario, crane: CraneSpec | None = None) -> dict[str, np.ndarray]:
    """Every output channel of a run plus ``payload_mass`` and ``wind_direction``."""
    crane = crane if crane is not None else load_crane(scenario.crane)
    run = simulate(scenario, crane)
    channels = dict(run.channels)
    n = channels["time"].size
    channels["payload_mass"] = np.full(n, payload_mass(crane, scenario))
    channels["wind_direction"] = np.full(n, scenario.wind.direction)
    return channels
