"""The cross-check, short: the reduced model and the prototype agree on the same scenarios;
on the whole-crane scenarios the prototype's corner loads follow the closed-form statics.

The full 10-12 s runs, with figures and the agreement table of ``docs/validation.md``, are
``benchmarks/crosscheck_prototype.py``.
"""

from __future__ import annotations

import pytest

from cranesense.physics.model import CHANNELS
from cranesense.physics.simulation import simulate_batch as simulate_reduced
from cranesense.prototype import simulate_batch
from cranesense.prototype.crosscheck import (
    PORTAL_SCENARIOS,
    agreement,
    corner_statics,
    crosscheck_scenarios,
    portal_agreement,
    portal_scenarios,
)

WHEEL_LOAD = 0.02
"""RMS wheel-load difference, outside impact transients, relative to nominal (target 5%)."""
LATERAL_OFFSET = 5e-4
"""RMS lateral-offset difference [m] (the safety limit is 10 mm). The prototype's trolley rides
on the portal, whose sway and rocking the reduced model's trolley does not feel: on the settled
rail of ``storm-gust`` it creeps sideways by a few tenths of a millimetre more (0.38 mm RMS
difference measured, 0.006 mm on a rigid gantry)."""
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


CORNER_LOAD = 0.05
"""RMS corner-load difference relative to each corner's nominal load (issue 14: 5%)."""
PORTAL_SECONDS = 6.0
"""Length of the whole-crane runs here (the full runs: benchmarks/crosscheck_prototype.py)."""


@pytest.fixture(scope="module")
def portal_runs(crane):
    scenarios = [sc.replace(duration=PORTAL_SECONDS) for sc in portal_scenarios()]
    assert [sc.name for sc in scenarios] == list(PORTAL_SCENARIOS)
    return scenarios, simulate_batch(scenarios, crane, threads=2)


def test_portal_corner_loads_follow_the_closed_form_statics(portal_runs):
    _, runs = portal_runs
    for run in runs:
        a = portal_agreement(run, corner_statics(run))
        for corner, rmse in a.corner_load.items():
            assert rmse <= CORNER_LOAD, f"{a.scenario} {corner}: {rmse:.2%}"
        # and the scenario does move the corners' loads
        assert max(a.change.values()) > 0.05, a.scenario


@pytest.mark.skipif(
    "gantry_load_A1" not in CHANNELS, reason="the reduced model has no portal channels yet"
)
def test_portal_corner_loads_agree_with_the_reduced_model(crane, portal_runs):
    scenarios, runs = portal_runs
    for run, reduced in zip(runs, simulate_reduced(scenarios, crane), strict=True):
        a = portal_agreement(reduced, run)
        for corner, rmse in a.corner_load.items():
            assert rmse <= CORNER_LOAD, f"{a.scenario} {corner}: {rmse:.2%}"
