"""The optional ``[advisory]`` group of a crane file."""

from __future__ import annotations

import pytest

from cranesense.spec import SpecError, parse_crane
from cranesense.spec.crane import Advisory


def test_a_crane_file_without_the_group_gets_the_defaults(crane):
    data = crane.values()
    data.pop("advisory")
    mine = parse_crane(data, source="old.toml")
    assert mine.advisory == Advisory()
    assert mine.advisory.alarm_wind == 20.0


def test_preset_states_its_advisory_values(crane):
    assert crane.advisory.alarm_wind == 20.0
    assert crane.advisory.pre_alarm_wind < crane.advisory.alarm_wind
    assert crane.provenance["advisory.alarm_wind"].startswith("REFERENCE.md")
    assert crane.provenance["advisory.reference_area_per_mass"].startswith("REFERENCE.md")


def test_alarm_below_pre_alarm_fails_with_one_line(crane):
    data = crane.values()
    data["advisory"]["alarm_wind"] = 10.0
    with pytest.raises(SpecError) as err:
        parse_crane(data, source="mine.toml")
    assert "must exceed pre_alarm_wind" in str(err.value) and "\n" not in str(err.value)


def test_a_stated_unit_must_be_si(crane):
    data = crane.values()
    data["advisory"]["horizon"] = {"value": 10.0, "unit": "min"}
    with pytest.raises(SpecError, match="expected 's'"):
        parse_crane(data, source="mine.toml")
