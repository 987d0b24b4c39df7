"""What the real-time service asks of a model: step many cranes at once.

An estimator advances each crane's recurrent state by one model step from its latest measured
channels and returns the six safety outputs, in SI units (N for wheel loads, m for offsets).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Protocol

import numpy as np

from cranesense.physics.simulation import nominal_wheel_loads_for
from cranesense.spec import CraneSpec

OUTPUTS: tuple[str, ...] = (
    "wheel_load_FL",
    "wheel_load_FR",
    "wheel_load_RL",
    "wheel_load_RR",
    "lateral_offset",
    "vertical_lift",
)


class Estimator(Protocol):
    """A streaming model over a batch of cranes."""

    @property
    def features(self) -> tuple[str, ...]:
        """Input channel names, in column order of ``x``."""
        ...

    @property
    def outputs(self) -> tuple[str, ...]:
        """Output names, in column order of the result (a permutation of :data:`OUTPUTS`)."""
        ...

    @property
    def sample_rate(self) -> float:
        """Steps per second the model was trained at [Hz]."""
        ...

    @property
    def version(self) -> int: ...

    def step(self, keys: Sequence[int], x: np.ndarray) -> np.ndarray:
        """Advance the cranes ``keys`` by one step; ``x`` is ``(len(keys), n_features)``."""
        ...

    def forget(self, key: int) -> None:
        """Drop a crane's recurrent state (it restarts from rest on its next step)."""
        ...


class NominalLoads:
    """Nominal wheel loads of one crane for the hoisted mass a load pin reports.

    The mass is rounded to ``resolution`` kg so the static solve runs once per load, not per
    sample.
    """

    def __init__(self, crane: CraneSpec, resolution: float = 10.0) -> None:
        self.crane = crane
        self.resolution = resolution

        @lru_cache(maxsize=256)
        def _solve(key: int) -> dict[str, float]:
            return nominal_wheel_loads_for(crane, key * resolution)

        self._solve = _solve

    def __call__(self, hoisted_mass: float) -> dict[str, float]:
        """Per-wheel nominal load [N] with ``hoisted_mass`` [kg] (gate and lifting beam)."""
        return self._solve(round(max(hoisted_mass, 0.0) / self.resolution))
