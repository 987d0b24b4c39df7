"""The crane parameter set: the preset, provenance, validation, files."""

from __future__ import annotations

from typing import get_args

import pytest

from cranesense.spec import CraneSpec, SpecError, crane_presets, load_crane, parse_crane
from cranesense.spec.loading import read_toml


def leaf_keys(model: type, prefix: str = "") -> list[str]:
    keys = []
    for name, field in model.model_fields.items():
        ann = field.annotation
        groups = [a for a in get_args(ann) if hasattr(a, "model_fields")]  # an optional group
        ann = groups[0] if groups else ann
        if isinstance(ann, type) and hasattr(ann, "model_fields"):
            keys += leaf_keys(ann, f"{prefix}{name}.")
        elif name not in {"name", "description", "provenance"}:
            keys.append(f"{prefix}{name}")
    return keys


def test_preset_is_listed_and_loads(crane):
    assert "hydropower-150t" in crane_presets()
    assert crane.name == "hydropower-150t"


def test_preset_has_about_80_kN_per_wheel_with_the_20_t_gate(crane):
    hoisted = crane.gate.rated_mass + crane.hoist.lifting_beam_mass
    per_wheel = (crane.trolley.mass + hoisted) * crane.environment.gravity / 4
    assert per_wheel == pytest.approx(80e3, rel=0.01)
    assert crane.gate.rated_mass == 20000.0


def test_paper_values(crane):
    assert crane.aerodynamics.air_density == 1.2226
    assert crane.aerodynamics.drag_coefficient_gate == 1.2
    assert crane.aerodynamics.drag_coefficient_trolley == 1.2
    assert crane.safety.wheel_load_warning == 0.10
    assert crane.safety.wheel_load_alarm == 0.20
    assert crane.safety.lateral_offset_limit == 0.010


def test_every_value_has_a_provenance(crane):
    for key in leaf_keys(CraneSpec):
        source = crane.provenance.get(key)
        assert source, f"{key} has no provenance"
        assert source.startswith(("paper", "GB/T", "assumed", "REFERENCE", "standard")), key


def test_series_stiffness_is_softer_than_both_parts(crane):
    w = crane.wheels
    assert w.stiffness < min(w.hertz_stiffness, w.frame_stiffness)
    assert 1 / w.stiffness == pytest.approx(1 / w.hertz_stiffness + 1 / w.frame_stiffness)


def test_with_values_copies_and_marks_override(crane):
    lighter = crane.with_values(trolley={"mass": 9000.0})
    assert lighter.trolley.mass == 9000.0
    assert crane.trolley.mass != 9000.0
    assert lighter.provenance["trolley.mass"] == "override"
    assert lighter.spec_hash() != crane.spec_hash()
    with pytest.raises(KeyError):
        crane.with_values(trolley={"colour": "red"})


def test_spec_hash_ignores_provenance_names_and_thresholds(crane):
    relabelled = crane.model_copy(update={"provenance": {}, "name": "other"})
    assert relabelled.spec_hash() == crane.spec_hash()
    stricter = crane.with_values(safety={"wheel_load_warning": 0.05})
    assert stricter.spec_hash() == crane.spec_hash()
    stiffer = crane.with_values(wheels={"frame_stiffness": 6e7})
    assert stiffer.spec_hash() != crane.spec_hash()


def preset_data(crane) -> dict:
    return crane.values()


def test_user_file_round_trip(tmp_path, crane):
    import tomli_w

    path = tmp_path / "mine.toml"
    path.write_bytes(tomli_w.dumps(crane.values()).encode())
    mine = load_crane(path)
    assert mine.values() == crane.values()
    assert mine.provenance["trolley.mass"] == "user file"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["trolley"].update(mass=-5.0), "trolley.mass = -5.0"),
        (lambda d: d["trolley"].pop("wheelbase"), "missing key 'trolley.wheelbase'"),
        (lambda d: d["trolley"].update(mass="heavy"), "trolley.mass = 'heavy'"),
        (lambda d: d["wheels"].update(colour=1), "unknown key 'wheels.colour'"),
        (lambda d: d["trolley"].update(mass={"value": 11.0, "unit": "t"}), "expected 'kg'"),
        (lambda d: d["safety"].update(wheel_load_alarm=0.05), "must exceed"),
        (lambda d: d["trolley"].update(driven_wheels=["FL", "XX"]), "trolley.driven_wheels.1"),
    ],
)
def test_invalid_values_fail_with_one_line(crane, change, message):
    data = crane.values()
    change(data)
    with pytest.raises(SpecError) as err:
        parse_crane(data, source="mine.toml")
    text = str(err.value)
    assert message in text
    assert "\n" not in text
    assert text.startswith("mine.toml")


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("mass = = 3\n")
    with pytest.raises(SpecError, match="not valid TOML"):
        read_toml(bad)
    with pytest.raises(SpecError, match="no such file"):
        load_crane(tmp_path / "none.toml")
    with pytest.raises(SpecError, match="neither a preset"):
        load_crane("hydropower-9000t")
