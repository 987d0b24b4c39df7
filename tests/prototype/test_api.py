"""The prototype's interface: the reduced model's channels, grid and nominal loads; batches."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.physics.model import CHANNELS, PORTAL_CHANNELS
from cranesense.physics.simulation import SimulationError, nominal_wheel_loads
from cranesense.physics.simulation import simulate as simulate_reduced
from cranesense.prototype import simulate, simulate_batch
from cranesense.prototype.model import PrototypeModel
from cranesense.prototype.simulation import run_models
from cranesense.spec import load_scenario

from .conftest import still


@pytest.fixture(scope="module")
def short_hazard():
    return load_scenario("paper-hazard").replace(duration=1.5)


def test_channels_grid_and_nominal_loads_are_the_reduced_models(crane, short_hazard):
    proto = simulate(short_hazard, crane)
    reduced = simulate_reduced(short_hazard, crane)
    assert proto.model == "prototype" and reduced.model == "reduced"
    # the reduced model's channels, then the portal's (the reduced model's own once it has them)
    assert list(proto.channels) == list(dict.fromkeys((*CHANNELS, *PORTAL_CHANNELS)))
    np.testing.assert_allclose(proto.time, reduced.time, atol=1e-9)
    assert proto.nominal_wheel_load == nominal_wheel_loads(crane, short_hazard)
    for name, values in proto.channels.items():
        assert values.shape == proto.time.shape and np.all(np.isfinite(values)), name
    # channels that are inputs are the reduced model's own
    np.testing.assert_allclose(proto["wind_speed"], reduced["wind_speed"], rtol=1e-12)
    np.testing.assert_allclose(proto["hoist_speed"], reduced["hoist_speed"], rtol=1e-12)


def test_batch_on_threads_gives_the_single_runs(crane, short_hazard):
    other = still(duration=1.0, output_rate=50.0, payload={"theta0": 0.05})
    scenarios = [short_hazard, other, short_hazard.replace(name="b", seed=7, duration=1.0)]
    batch = simulate_batch(scenarios, crane, threads=2)
    assert [r.scenario.name for r in batch] == [s.name for s in scenarios]
    for sc, r in zip(scenarios, batch, strict=True):
        alone = simulate(sc, crane)
        assert r.time.size == int(sc.duration * sc.output_rate) + 1
        for name in CHANNELS:
            np.testing.assert_array_equal(r[name], alone[name], err_msg=name)


def test_brakes_hold_their_carriages(crane):
    sc = still(
        duration=2.0,
        trolley={"brake": True, "torque": [[0.0, 9000.0]]},
        gantry={"brake": True, "torque": [[0.0, 40000.0]]},
        wind={"mean_speed": 25.0, "direction": 0.7},
    )
    r = simulate(sc, crane)
    assert np.ptp(r["trolley_x"]) < 1e-5
    assert np.ptp(r["gantry_y"]) < 1e-5


def test_hoisting_follows_the_winch(crane):
    sc = still(duration=3.0, hoist={"speed": [[0.0, 0.0], [0.5, -0.2], [2.5, -0.2], [3.0, 0.0]]})
    r = simulate(sc, crane)
    reduced = simulate_reduced(sc, crane)
    # the elastic rope follows the inextensible one within its stretch (a few mm)
    np.testing.assert_allclose(r["rope_length"], reduced["rope_length"], atol=5e-3)
    assert r["rope_length"][-1] == pytest.approx(12.0 - 0.2 * 2.5, abs=5e-3)


def test_divergence_is_reported(crane):
    """A blown-up step (here: a non-finite wind force from t = 0.5 s) is caught and reported."""
    pm = PrototypeModel(crane, still(duration=1.0))
    honest = pm.controls

    def poisoned(step, nstep, feedback):
        out = honest(step, nstep, feedback)
        if step * pm.dt >= 0.5 - 1e-9:
            out[:, pm.model.nu :] = np.inf
        return out

    pm.controls = poisoned
    with pytest.raises(SimulationError, match=r"diverged at t = 0\.500"):
        run_models([pm])
    (run,) = run_models([pm], raise_on_failure=False)
    loads = run["wheel_load_FL"]
    assert np.isfinite(loads[:50]).all() and np.isnan(loads[50:]).all()
