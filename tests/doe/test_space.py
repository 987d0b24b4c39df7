"""Factor ranges: defaults and the NAME=MIN:MAX syntax."""

from __future__ import annotations

import math

import pytest

from cranesense.doe.space import DesignError, Range, default_ranges, merge_ranges, parse_range


def test_defaults_are_the_papers_input_space_and_the_cranes_gate(crane):
    r = default_ranges(crane)
    assert r["trolley_torque"] == Range(7500.0, 13000.0)
    assert r["wind_speed"] == Range(9.2, 35.0)
    assert r["payload_mass"] == Range(0.0, crane.gate.rated_mass)
    heavier = crane.with_values(gate={"rated_mass": 30000.0})
    assert default_ranges(heavier)["payload_mass"].high == 30000.0


@pytest.mark.parametrize(
    ("text", "name", "low", "high"),
    [
        ("wind_speed=9.2:35", "wind_speed", 9.2, 35.0),
        ("payload_mass=0:20t", "payload_mass", 0.0, 20000.0),
        ("wind_direction=0:90deg", "wind_direction", 0.0, math.pi / 2),
        ("rope_length = 12", "rope_length", 12.0, 12.0),
        ("trolley_torque=-2:3kN*m", "trolley_torque", -2000.0, 3000.0),
    ],
)
def test_parse_range(text, name, low, high):
    got_name, got = parse_range(text)
    assert got_name == name
    assert got.low == pytest.approx(low) and got.high == pytest.approx(high)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("wind_speed=35:9.2", "greater than MAX"),
        ("gust=1:2", "unknown factor 'gust'"),
        ("seed=1:5", "drawn per run"),
        ("wind_speed=1:x", "with numbers"),
        ("wind_speed", "expected NAME=MIN:MAX"),
        ("wind_speed=0:inf", "finite"),
        ("payload_mass=-1:5", "at least 0"),
        ("rope_length=0:5", "positive"),
        ("payload_mass=0:20lb", "unit 'lb'"),
        ("wind_speed=1:2:3", "with numbers"),
    ],
)
def test_bad_ranges_are_one_line_errors(text, needle):
    with pytest.raises(DesignError, match=None) as info:
        parse_range(text)
    message = str(info.value)
    assert needle in message and "\n" not in message


def test_merge_overrides_and_refuses_a_factor_twice(crane):
    merged = merge_ranges(default_ranges(crane), ["wind_speed=10:20"])
    assert merged["wind_speed"] == Range(10.0, 20.0)
    assert merged["trolley_torque"] == Range(7500.0, 13000.0)
    with pytest.raises(DesignError, match="given twice"):
        merge_ranges(default_ranges(crane), ["wind_speed=10:20", "wind_speed=1:2"])
