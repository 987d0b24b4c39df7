"""Scenarios written as TOML read back unchanged."""

from __future__ import annotations

import tomllib

from cranesense.scenario import ramp_scenario, scenario_toml
from cranesense.spec import load_scenario, parse_scenario


def test_ramp_scenario_round_trips_exactly(tmp_path):
    sc = ramp_scenario(
        12.345678901234567,
        7777.123456789012,
        14119.68,
        direction=2.4219850016073834,
        seed=939329097,
        rope_length=8.5697502872769,
        name="run-00003",
        description="a run",
    )
    text = scenario_toml(sc, "first line\nsecond line")
    assert text.startswith("# first line\n# second line\n")
    assert parse_scenario(tomllib.loads(text)) == sc
    path = tmp_path / "run.toml"
    path.write_text(text)
    assert load_scenario(path) == sc
    # profiles stay on one line each
    assert "torque = [[0.0, 0.0], [3.0, 7777.123456789012]]" in text


def test_settlement_and_optional_areas_survive(tmp_path):
    sc = ramp_scenario(20.0, 9000.0, 0.0).replace(
        track={"settlement": {"FL": 0.005}}, payload={"area_x": 10.0}
    )
    back = parse_scenario(tomllib.loads(scenario_toml(sc)))
    assert back == sc
    assert back.track.of("FL") == 0.005
    assert back.payload.area_x == 10.0 and back.payload.area_y is None


def test_ramp_name_defaults_and_can_be_given():
    assert ramp_scenario(27.0, 11000.0, 20000.0).name == "ramp-27-11000-20000"
    assert ramp_scenario(27.0, 11000.0, 20000.0, name="run-00001").name == "run-00001"
