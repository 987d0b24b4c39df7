"""The storm criteria: the built-in storms, thresholds either side, nothing invented."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cranesense.physics.simulation import simulate
from cranesense.safety import Operation, Verdict, assess_operation, storm
from cranesense.safety.storm_criteria import running_mean, storm_reasons
from cranesense.spec import WHEELS, load_scenario


def _assess(name: str, crane):
    sc = load_scenario(name)
    r = simulate(sc, crane)
    return assess_operation(r.channels, r.nominal_wheel_load, crane, Operation.of(sc, crane))


def _criteria(a) -> set[str]:
    return {r.criterion for r in a.reasons}


def test_paper_hazard_is_danger_with_its_true_reasons(crane):
    a = _assess("paper-hazard", crane)
    assert a.verdict is Verdict.DANGER
    assert {"runaway", "wind_limit", "brake_margin"} <= _criteria(a)
    runaway = next(r for r in a.reasons if r.criterion == "runaway")
    assert "trolley" in runaway.message and runaway.value > 1.1 * crane.trolley.max_speed


def test_calm_stays_safe(crane):
    a = _assess("calm", crane)
    assert a.verdict is Verdict.SAFE and a.reasons == ()
    assert a.storm["trolley"]["brake_margin_min"] > crane.safety.brake_margin_warning


def test_storm_runaway_slides_into_the_buffer_and_storm_parked_holds(crane):
    runaway = _assess("storm-runaway", crane)
    assert runaway.verdict is Verdict.DANGER
    assert {"runaway", "brake_margin", "buffer_impact"} <= _criteria(runaway)
    first = runaway.storm["gantry"]["impacts"][0]
    assert first["speed"] > crane.gantry.buffer.rated_speed
    parked = _assess("storm-parked", crane)
    # the clamps hold it and the portal stands (its corners change by about half in the 45 m/s
    # storm, short of the alarm): a storm to watch, not a crane to stop
    assert parked.verdict is Verdict.WARNING
    assert parked.storm["portal"]["stability_margin_min"] > crane.safety.stability_margin_warning
    assert parked.storm["gantry"]["speed_max"] < crane.safety.moving_speed
    assert parked.storm["gantry"]["brake_margin_min"] > crane.safety.brake_margin_warning


def _columns(n: int = 50, wind: float = 0.0, speed: float = 0.0, torque: float = 0.0):
    t = np.arange(n) * 0.1
    cols = {"time": t, "wind_speed": np.full(n, wind), "trolley_speed": np.full(n, speed)}
    cols["gantry_speed"] = np.zeros(n)
    cols["trolley_torque"] = np.full(n, torque)
    cols["lateral_offset"] = cols["vertical_lift"] = np.zeros(n)
    for w in WHEELS:
        cols[f"wheel_load_{w}"] = np.full(n, 80e3)
    return cols


def _op(**kw) -> Operation:
    base = dict(
        trolley_brake=True,
        gantry_brake=True,
        rail_clamps=False,
        storm_pin=False,
        wind_direction=0.0,
        hoisted_mass=21500.0,
    )
    return Operation(**{**base, **kw})


def test_brake_margin_thresholds_either_side(crane):
    hold = storm.trolley_hold(crane, [80e3] * 4, braked=True)
    area = storm.drag_area(crane, "trolley", 21500.0)
    lim = crane.safety

    def wind_for(margin: float) -> float:  # the wind at which hold / F = margin
        return math.sqrt(2 * hold / margin / (crane.aerodynamics.air_density * area))

    for margin, expected in ((1.25, None), (1.15, Verdict.WARNING), (0.95, Verdict.DANGER)):
        reasons, summary = storm_reasons(_columns(wind=wind_for(margin)), crane, _op())
        fired = [r for r in reasons if r.criterion == "brake_margin"]
        assert summary["trolley"]["brake_margin_min"] == pytest.approx(margin, rel=1e-9)
        assert [r.verdict for r in fired] == ([] if expected is None else [expected])
    assert lim.brake_margin_alarm < 1.15 < lim.brake_margin_warning


def test_no_wind_leaves_the_margin_unbounded_and_null_in_json(crane):
    cols = _columns(wind=0.0)
    a = assess_operation(cols, {w: 80e3 for w in WHEELS}, crane, _op())
    data = json.loads(json.dumps(a.to_json()))
    assert data["storm"]["trolley"]["brake_margin_min"] is None
    assert "brake_margin" not in _criteria(a)


def test_runaway_braked_moving_and_overspeed(crane):
    lim, rated = crane.safety, crane.trolley.max_speed
    slow = 0.5 * lim.moving_speed
    assert storm_reasons(_columns(speed=slow), crane, _op())[0] == []
    braked = storm_reasons(_columns(speed=2 * lim.moving_speed), crane, _op())[0]
    assert [r.criterion for r in braked] == ["runaway"]
    driven = _op(trolley_brake=False)
    at_rated = storm_reasons(_columns(speed=1.05 * rated, torque=100.0), crane, driven)[0]
    assert "runaway" not in {r.criterion for r in at_rated}
    over = storm_reasons(_columns(speed=1.2 * rated, torque=100.0), crane, driven)[0]
    assert "runaway" in {r.criterion for r in over}


def test_wind_limit_only_while_working(crane):
    pre, alarm = storm.wind_limits(crane, 21500.0)
    parked = storm_reasons(_columns(wind=alarm + 1.0), crane, _op())[0]
    assert "wind_limit" not in {r.criterion for r in parked}
    for wind, expected in ((0.5 * (pre + alarm), Verdict.WARNING), (alarm + 1.0, Verdict.DANGER)):
        cols = _columns(wind=wind, torque=1000.0)
        fired = [r for r in storm_reasons(cols, crane, _op())[0] if r.criterion == "wind_limit"]
        assert [r.verdict for r in fired] == [expected]


def test_missing_channels_skip_their_criteria(crane):
    cols = {"time": np.arange(5.0)}
    reasons, summary = storm_reasons(cols, crane, _op())
    assert reasons == [] and summary == {}


def test_running_mean_is_the_trailing_window():
    t = np.arange(10.0)
    v = np.arange(10.0)
    np.testing.assert_allclose(running_mean(t, v, 2.0), [0, 0.5, 1, 2, 3, 4, 5, 6, 7, 8])
