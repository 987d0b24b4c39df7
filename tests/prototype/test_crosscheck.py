"""The cross-check, short: the reduced model and the prototype agree on the same scenarios.

The full 10-12 s runs, with figures and the agreement table of ``docs/validation.md``, are
``benchmarks/crosscheck_prototype.py``.
"""

from __future__ import annotations

import pytest

from cranesense.physics.simulation import simulate_batch as simulate_reduced
from cranesense.prototype import simulate_batch
from cranesense.prototype.crosscheck import agreement, crosscheck_scenarios

WHEEL_LOAD = 0.02
"""RMS wheel-load difference, outside impact transients, relative to nominal (target 5%)."""
LATERAL_OFFSET = 3e-4
"""RMS lateral-offset difference [m] (the safety limit is 10 mm)."""
SWING = 0.01
"""RMS swing-angle difference [rad]; the gate's own inertia, which the reduced model lacks,
makes most of it."""


@pytest.fixture(scope="module")
def pairs(crane):
    scenarios = [sc.replace(duration=4.0) for sc in crosscheck_scenarios()]
    names = [sc.name for sc in scenarios]
    assert {"calm", "paper-hazard", "paper-hazard-settled"} <= set(names)
    assert any(sc.track.of("RR") == pytest.approx(0.005) for sc in scenarios)
    reduced = simulate_reduced(scenarios, crane)
    prototype = simulate_batch(scenarios, crane, threads=2)
    return [agreement(r, p) for r, p in zip(reduced, prototype, strict=True)]


def test_wheel_loads_agree(pairs):
    for a in pairs:
        for wheel, rmse in a.wheel_load.items():
            assert rmse <= WHEEL_LOAD, f"{a.scenario} {wheel}: {rmse:.2%}"


def test_lateral_offset_and_swing_agree(pairs):
    for a in pairs:
        assert a.lateral_offset <= LATERAL_OFFSET, a.scenario
        assert a.theta <= SWING and a.phi <= SWING, a.scenario
