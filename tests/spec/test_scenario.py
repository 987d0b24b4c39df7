"""Scenario files: the built-ins, profiles, validation."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.spec import (
    Profile,
    Scenario,
    SpecError,
    load_scenario,
    parse_scenario,
    scenario_names,
)


def test_builtins_are_listed_and_valid():
    names = scenario_names()
    assert {"paper-hazard", "calm", "storm-gust"} <= set(names)
    for name in names:
        assert load_scenario(name).name == name


def test_paper_hazard_is_the_paper_case():
    sc = load_scenario("paper-hazard")
    assert sc.duration == 10.0
    assert sc.payload.mass == 20000.0
    assert sc.trolley.torque(0.0) == 0.0
    assert sc.trolley.torque.maximum() == 11000.0
    assert sc.wind.mean_speed(sc.duration) == 27.0  # Beaufort 10
    assert sc.trolley.speed0 == 0.0 and not sc.trolley.brake


def test_profile_is_piecewise_linear_and_held_at_the_ends():
    p = Profile(points=((1.0, 0.0), (3.0, 10.0)))
    assert p(0.0) == 0.0
    assert p(2.0) == pytest.approx(5.0)
    assert p(9.0) == 10.0
    assert np.allclose(p(np.array([1.5, 2.5])), [2.5, 7.5])
    assert Profile.model_validate({"points": 4.0})(100.0) == 4.0


def test_round_trip_through_json():
    sc = load_scenario("storm-gust")
    assert Scenario.model_validate_json(sc.model_dump_json()) == sc


def test_replace_validates_and_leaves_the_original():
    sc = load_scenario("calm")
    longer = sc.replace(duration=20.0, wind={"intensity": 0.3})
    assert longer.duration == 20.0 and longer.wind.intensity == 0.3
    assert sc.duration == 10.0
    with pytest.raises(ValueError):
        sc.replace(duration=-1.0)


def base() -> dict:
    return {"name": "x", "duration": 5.0, "payload": {"mass": 1000.0, "rope_length": 10.0}}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["payload"].pop("mass"), "missing key 'payload.mass'"),
        (lambda d: d.update(duration="ten"), "duration = 'ten'"),
        (lambda d: d["payload"].update(mass=-1.0), "payload.mass = -1.0"),
        (lambda d: d.update(wind={"turbulence": "gusty"}), "wind.turbulence = 'gusty'"),
        (lambda d: d.update(track={"settlement": {"XX": 0.01}}), "track.settlement.XX"),
        (lambda d: d.update(trolley={"torque": [[2.0, 1.0], [1.0, 2.0]]}), "ascending"),
        (lambda d: d.update(model={"swing": "quintic"}), "model.swing = 'quintic'"),
        (lambda d: d.update(colour="red"), "unknown key 'colour'"),
    ],
)
def test_bad_scenarios_fail_with_one_line(change, message):
    data = base()
    change(data)
    with pytest.raises(SpecError) as err:
        parse_scenario(data, source="s.toml")
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_scenario_name():
    with pytest.raises(SpecError, match="neither a built-in"):
        load_scenario("hurricane")
