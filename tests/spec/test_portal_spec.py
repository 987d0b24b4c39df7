"""The portal's values in ``[gantry]``, the height profile and the older keys they replace."""

from __future__ import annotations

import pytest

from cranesense.spec import SpecError, parse_crane
from cranesense.spec.crane import CORNERS, PORTAL_FIELDS


def test_preset_describes_its_portal_with_provenance(crane):
    ga = crane.gantry
    assert ga.has_portal
    assert (ga.span, ga.base, ga.rail_height) == (16.0, 12.0, 30.0)
    for name in (*PORTAL_FIELDS, "rail_height", "corner_damping_ratio"):
        assert crane.provenance[f"gantry.{name}"], name
    assert crane.aerodynamics.height_profile == "none"
    assert not crane.aerodynamics.height_factor
    assert CORNERS == ("A1", "A2", "B1", "B2")


def test_preset_stability_limits(crane):
    lim = crane.safety
    assert lim.stability_margin_warning == pytest.approx(1 / 0.9, rel=1e-15)
    assert lim.stability_margin_alarm == 1.0
    assert (lim.corner_load_warning, lim.corner_load_alarm) == (0.50, 0.75)


def _older(crane, elevation=30.0, flag=False):
    data = crane.values()
    del data["gantry"]["rail_height"]
    del data["aerodynamics"]["height_profile"]
    data["aerodynamics"]["trolley_elevation"] = {"value": elevation, "source": "old file"}
    data["aerodynamics"]["height_factor"] = flag
    return data


@pytest.mark.parametrize(("flag", "profile"), [(False, "none"), (True, "gbt3811")])
def test_an_older_file_reads_as_today(crane, flag, profile):
    mine = parse_crane(_older(crane, 25.0, flag), source="old.toml")
    assert mine.gantry.rail_height == 25.0
    assert mine.aerodynamics.height_profile == profile
    expected = "old file (read from aerodynamics.trolley_elevation)"
    assert mine.provenance["gantry.rail_height"] == expected


def test_older_and_newer_keys_must_agree(crane):
    data = _older(crane, 25.0)
    data["gantry"]["rail_height"] = 30.0
    with pytest.raises(SpecError) as err:
        parse_crane(data, source="mine.toml")
    text = str(err.value)
    assert "trolley_elevation = 25.0" in text and "rail_height = 30.0" in text
    assert "\n" not in text
    data = _older(crane, flag=True)
    data["aerodynamics"]["height_profile"] = "none"
    with pytest.raises(SpecError, match="height_factor = true disagrees"):
        parse_crane(data, source="mine.toml")


def test_the_run_file_path_reads_older_cranes_too(crane):
    from cranesense.spec import CraneSpec

    data = _older(crane, 30.0)
    data["aerodynamics"]["trolley_elevation"] = 30.0
    assert CraneSpec.model_validate(data).values() == crane.values()


def test_a_file_without_the_portal_still_loads(crane):
    data = crane.values()
    for name in PORTAL_FIELDS:
        del data["gantry"][name]
    mine = parse_crane(data, source="old.toml")
    assert not mine.gantry.has_portal


def test_half_a_portal_fails_with_one_line(crane):
    data = crane.values()
    del data["gantry"]["base"]
    with pytest.raises(SpecError) as err:
        parse_crane(data, source="mine.toml")
    text = str(err.value)
    assert "gantry.span = 16.0 is given but gantry.base is not" in text and "\n" not in text


@pytest.mark.parametrize(
    ("group", "key", "value", "message"),
    [
        ("gantry", "span", -1.0, "gantry.span = -1.0"),
        ("gantry", "sway_frequency_x", 0.0, "gantry.sway_frequency_x = 0.0"),
        ("gantry", "corner_wheels", 0, "gantry.corner_wheels = 0"),
        ("aerodynamics", "height_profile", "log", "aerodynamics.height_profile = 'log'"),
        ("safety", "stability_margin_warning", 1.0, "stability_margin_warning"),
        ("safety", "corner_load_alarm", 0.05, "must exceed"),
        ("gantry", "span", 10.0, "reaches beyond the ground rails"),
    ],
)
def test_bad_portal_values_fail_with_one_line(crane, group, key, value, message):
    data = crane.values()
    data[group][key] = value
    with pytest.raises(SpecError) as err:
        parse_crane(data, source="mine.toml")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_stated_unit_must_be_hz(crane):
    data = crane.values()
    data["gantry"]["sway_frequency_y"] = {"value": 1.2, "unit": "rad/s"}
    with pytest.raises(SpecError, match="expected 'Hz'"):
        parse_crane(data, source="mine.toml")
