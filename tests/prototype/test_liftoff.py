"""Lift-off: at the force rigid-body statics predicts, and told apart from a short unloading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.physics.model import CHANNELS
from cranesense.physics.simulation import RunResult
from cranesense.physics.wind import wind_force
from cranesense.prototype import simulate
from cranesense.prototype.liftoff import LIFT_GAP, lifted, liftoff_times
from cranesense.spec import WHEELS

from .conftest import G, still, without_portal


@pytest.fixture(scope="module")
def tipping(crane):
    """A lateral wind on the trolley alone, ramped slowly past its tipping point, on a rigid
    gantry (the 180 m/s the test needs would sway the portal far beyond any real storm).

    The empty beam carries no wind area, the braked gantry none either. Friction gives way at
    about 65 m/s and the trolley slides onto its leeward flanges; lift-off is due at 159 m/s.
    """
    quiet = without_portal(crane).with_values(
        hoist={"lifting_beam_area_x": 0.0, "lifting_beam_area_y": 0.0},
        gantry={"windward_area_y": 0.0},
    )
    sc = still(
        duration=10.0,
        payload={"mass": 0.0},
        wind={"mean_speed": [[0.0, 0.0], [1.0, 70.0], [11.0, 180.0]], "direction": math.pi / 2},
    )
    return quiet, simulate(sc, quiet)


def test_liftoff_at_the_statics_force(tipping):
    crane, r = tipping
    tr, ae = crane.trolley, crane.aerodynamics
    weight = (tr.mass + crane.hoist.lifting_beam_mass) * G
    # about the leeward rail: the flange reaction acts at rail-top level, the wind at the
    # centre of pressure; the weight at the rail gauge's middle
    statics = weight * (tr.rail_gauge / 2.0) / tr.cp_height
    times = liftoff_times(r)
    assert times["FL"] is None and times["RL"] is None  # the leeward side stays down
    assert times["FR"] is not None and times["RR"] is not None
    k = int(np.searchsorted(r.time, times["FR"]))
    force = wind_force(
        r["wind_speed"][k], tr.windward_area_y, ae.drag_coefficient_trolley, ae.air_density
    )
    assert force == pytest.approx(statics, rel=0.02)
    # it had slid across its free play onto the flanges first, and the impact there unloaded
    # the windward wheels for an instant, which is no lift-off
    assert r["lateral_offset"][k - 20] > crane.wheels.flange_clearance
    assert (r["wheel_load_FR"][: k - 100] <= 1.0).any()


def _run(loads: dict[str, np.ndarray], gaps: dict[str, np.ndarray], rate: float) -> RunResult:
    n = next(iter(loads.values())).size
    channels = {name: np.zeros(n) for name in CHANNELS}
    channels["time"] = np.arange(n) / rate
    for w in WHEELS:
        channels[f"wheel_load_{w}"] = loads.get(w, np.full(n, 8e4))
        channels[f"rail_gap_{w}"] = gaps.get(w, np.full(n, -1.6e-3))
    return RunResult(channels, crane=None, scenario=None, nominal_wheel_load={}, solver="test")  # type: ignore[arg-type]


def test_a_short_unloading_is_not_a_liftoff():
    n, rate = 100, 100.0
    brief = np.full(n, 8e4)
    brief[20:23] = 0.0  # 30 ms without load: an impact
    long = np.full(n, 8e4)
    long[50:58] = 0.0  # 80 ms: lifted
    r = _run({"FL": brief, "FR": long}, {}, rate)
    marks = lifted(r)
    assert not marks["FL"].any()
    assert marks["FR"][50:58].all() and marks["FR"].sum() == 8
    assert liftoff_times(r)["FR"] == pytest.approx(0.5)
    assert liftoff_times(r, min_time=0.02)["FL"] == pytest.approx(0.2)


def test_a_measured_gap_is_a_liftoff_however_short():
    n = 50
    gap = np.full(n, -1.6e-3)
    gap[10] = 2 * LIFT_GAP
    load = np.full(n, 8e4)
    load[10] = 0.0
    r = _run({"RL": load}, {"RL": gap}, 100.0)
    assert np.flatnonzero(lifted(r)["RL"]).tolist() == [10]
