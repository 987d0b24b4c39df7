"""The physics channel: wheel loads from the measured wheel-rail gaps.

Laser distance sensors measure each wheel frame's height above its rail head. While a wheel is
on the rail the contact and the frame are compressed by ``N / k``, so ``N = max(0, -k * gap)``
with ``k`` the crane spec's per-wheel stiffness (Hertz in series with the frame). Needs no
training: it is the check the fusion loop holds the surrogate against, and a model of its own.
SI units: m, N, kg.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cranesense.fusion.estimator import OUTPUTS
from cranesense.physics.trolley import wheel_offsets
from cranesense.spec import WHEELS, CraneSpec

GAPS: tuple[str, ...] = tuple(f"rail_gap_{w}" for w in WHEELS)


class RailGapEstimator:
    """Wheel loads, lateral offset and lift from the displacement sensors (stateless).

    Parameters
    ----------
    crane
        The crane; its wheel stiffness and geometry are used.
    sample_rate
        Steps per second expected [Hz].
    """

    def __init__(self, crane: CraneSpec, sample_rate: float = 100.0) -> None:
        self.crane = crane
        self._rate = sample_rate
        tr = crane.trolley
        x, y = wheel_offsets(tr.wheelbase, tr.rail_gauge, tr.cm_offset_x, tr.cm_offset_y)
        # least-squares plane through the four wheels, evaluated at the centre of mass
        jac = np.column_stack([np.ones(4), x, y])
        self._plane_at_cm = np.linalg.pinv(jac)[0]
        self._k = crane.wheels.stiffness
        self._g = crane.environment.gravity

    @property
    def features(self) -> tuple[str, ...]:
        return (*GAPS, "lateral_offset", "payload_mass")

    @property
    def outputs(self) -> tuple[str, ...]:
        return OUTPUTS

    @property
    def sample_rate(self) -> float:
        return self._rate

    @property
    def version(self) -> int:
        return 0

    def step(self, keys: Sequence[int], x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        gaps = x[:, :4]
        loads = np.maximum(0.0, -self._k * gaps)
        weight = (self.crane.trolley.mass + x[:, 5]) * self._g
        seated = -weight / (4.0 * self._k)
        lift = gaps @ self._plane_at_cm - seated
        return np.column_stack([loads, x[:, 4], lift])

    def forget(self, key: int) -> None:
        """Nothing to forget: the estimate holds no state."""
