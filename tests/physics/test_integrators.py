"""RK4 against the adaptive reference, batches, reproducibility and divergence."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.physics.integrators import RK4, ScipyReference
from cranesense.physics.simulation import SimulationError, simulate, simulate_batch
from cranesense.spec import load_scenario


@pytest.fixture(scope="module")
def hazard():
    return load_scenario("paper-hazard")


def test_rk4_matches_adaptive_reference(hazard):
    sc = hazard.replace(duration=5.0)
    fast = simulate(sc)
    ref = simulate(sc, solver=ScipyReference(rtol=1e-10, atol=1e-12, max_step=0.01))
    nominal = max(fast.nominal_wheel_load.values())
    assert np.max(np.abs(fast.wheel_loads() - ref.wheel_loads())) < 1e-3 * nominal
    assert np.max(np.abs(fast["theta"] - ref["theta"])) < 1e-5
    assert np.max(np.abs(fast["trolley_x"] - ref["trolley_x"])) < 1e-5


def test_halving_the_step_changes_little(hazard):
    sc = hazard.replace(duration=5.0)
    a = simulate(sc, solver=RK4(dt=0.002))
    b = simulate(sc, solver=RK4(dt=0.001))
    assert np.max(np.abs(a.wheel_loads() - b.wheel_loads())) < 10.0  # N, of 80 kN


def test_batch_equals_single_runs(hazard):
    scenarios = [
        hazard.replace(duration=3.0, seed=s, wind={"intensity": 0.1 * s}) for s in range(3)
    ]
    batch = simulate_batch(scenarios)
    for sc, r in zip(scenarios, batch, strict=True):
        alone = simulate(sc)
        assert np.array_equal(alone.wheel_loads(), r.wheel_loads())
    assert not np.array_equal(batch[1].wheel_loads(), batch[2].wheel_loads())


def test_batch_with_different_durations_and_rates(hazard):
    scenarios = [hazard.replace(duration=2.0), hazard.replace(duration=3.0, output_rate=50.0)]
    a, b = simulate_batch(scenarios)
    assert a.time.size == 201 and a.time[-1] == pytest.approx(2.0)
    assert b.time.size == 151 and b.time[-1] == pytest.approx(3.0)


def test_same_seed_same_run_other_seed_other_run(hazard):
    sc = hazard.replace(duration=3.0)
    assert np.array_equal(simulate(sc)["wind_speed"], simulate(sc)["wind_speed"])
    other = simulate(sc.replace(seed=sc.seed + 1))
    assert not np.array_equal(simulate(sc)["wind_speed"], other["wind_speed"])


def test_inputs_are_not_mutated(crane, hazard):
    before_crane = crane.model_dump()
    before_sc = hazard.model_dump()
    simulate(hazard.replace(duration=1.0), crane)
    assert crane.model_dump() == before_crane
    assert hazard.model_dump() == before_sc


def test_progress_reaches_one(hazard):
    seen: list[float] = []
    simulate(hazard.replace(duration=25.0), progress=seen.append)
    assert len(seen) >= 3 and seen[-1] == pytest.approx(1.0)
    assert seen == sorted(seen)


def test_divergence_is_reported_not_hidden(crane, hazard):
    rigid = crane.with_values(wheels={"frame_stiffness": 1e13, "hertz_stiffness": 1e13})
    with pytest.raises(SimulationError, match="diverged"):
        simulate(hazard.replace(duration=1.0), rigid, solver=RK4(dt=0.01))
    runs = simulate_batch(
        [hazard.replace(duration=1.0)], rigid, solver=RK4(dt=0.01), raise_on_failure=False
    )
    assert np.isnan(runs[0].wheel_loads()[-1]).all()


def test_rk4_rejects_a_silly_step():
    with pytest.raises(ValueError, match="dt"):
        RK4(dt=0.5)
