"""``cranesense envelope --whole-crane`` end to end: the boundary per direction against the
statics' closed forms, the CSV and figure, the simulated trolley criteria, one-line errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cranesense.cli.main import app

runner = CliRunner()
LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"
STATICS = "trolley_slide,gantry_corner,gantry_slide,overturning"
ULTIMATE = "trolley_slide,gantry_slide,overturning"


def _run(tmp_path, *args: str) -> dict:
    result = runner.invoke(
        app, ["envelope", "--whole-crane", "--json", "--out", str(tmp_path / "w.png"), *args]
    )
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _stability(*args: str) -> dict:
    result = runner.invoke(app, ["stability", "--no-plot", "--json", *args])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)["critical_wind"]


def test_statics_boundary_json_csv_and_figure(tmp_path):
    table = tmp_path / "boundary.csv"
    data = _run(tmp_path, "--criteria", STATICS, "--directions", "4", "--load", "20t",
                "--csv", str(table))  # fmt: skip
    assert data["whole_crane"] is True and data["payload_mass"] == 21500.0
    assert data["method"] == dict.fromkeys(STATICS.split(","), "statics")
    rows = {r["direction_deg"]: r for r in data["boundary"]}
    assert sorted(rows) == [0.0, 90.0, 180.0, 270.0]
    cw = _stability("--load", "20t")
    # across the rails: the trolley slides first (what its drive can brake = its brakes here)
    assert rows[0.0]["binding"] == "trolley_slide"
    assert rows[0.0]["wind_speed"] == pytest.approx(cw["trolley_slide_braked"], abs=1e-3)
    assert rows[0.0]["onsets"]["overturning"] == pytest.approx(
        cw["overturn_across_rails"], abs=1e-3
    )
    # along the rails: the gantry slides on its brakes before its corners reach the alarm
    assert rows[90.0]["binding"] == "gantry_slide"
    assert rows[90.0]["wind_speed"] == pytest.approx(cw["slide_braked"], abs=1e-3)
    assert rows[90.0]["onsets"]["gantry_corner"] > cw["slide_braked"]
    assert rows[90.0]["onsets"]["trolley_slide"] is None  # no wind along the girder
    with table.open() as f:
        lines = list(csv.reader(f))
    assert lines[0] == ["direction_deg", "wind_speed", "binding", *STATICS.split(",")]
    assert [line[2] for line in lines[1:]] == [rows[d]["binding"] for d in sorted(rows)]
    assert (tmp_path / "w.png").stat().st_size > 20_000


@pytest.mark.parametrize("clamps", [False, True])
def test_along_the_rails_without_the_corner_alarm_the_gantry_slides(tmp_path, clamps):
    args = ["--criteria", ULTIMATE, "--directions", "4", "--load", "20t"]
    data = _run(tmp_path, *args, *(["--clamps"] if clamps else []))
    along = data["boundary"][1]
    cw = _stability("--load", "20t")
    key = "slide_clamped" if clamps else "slide_braked"
    assert along["direction_deg"] == 90.0 and along["binding"] == "gantry_slide"
    assert along["wind_speed"] == pytest.approx(cw[key], abs=1e-3)


def test_the_light_portal_tips_across_the_rails_where_the_preset_does_not(tmp_path):
    light = _run(tmp_path, "--crane", str(LIGHT), "--criteria", ULTIMATE, "--load", "0",
                 "--directions", "4")  # fmt: skip
    cw = _stability("--crane", str(LIGHT), "--load", "0")
    across = light["boundary"][0]
    assert across["binding"] == "overturning"
    assert across["wind_speed"] == pytest.approx(cw["overturn_across_rails"], abs=1e-3)
    assert across["wind_speed"] < cw["trolley_slide_braked"]
    preset = _run(tmp_path, "--criteria", ULTIMATE, "--load", "0", "--directions", "4")
    assert preset["boundary"][0]["binding"] == "trolley_slide"
    assert preset["boundary"][0]["onsets"]["overturning"] > 90.0


def test_the_trolley_wheel_criteria_are_simulated_up_to_the_boundary(tmp_path):
    data = _run(tmp_path, "--directions", "2", "--max-wind", "12", "--load", "20t")
    assert data["method"]["trolley_wheel"] == "simulation"
    for row in data["boundary"]:
        assert row["trolley_wheel_checked_to"] == 12.0  # below the statics' 22 and 41 m/s
        assert row["onsets"]["trolley_wheel"] is None  # no DANGER at 12 m/s (Table 3)
    assert [r["binding"] for r in data["boundary"]] == ["trolley_slide", "trolley_slide"]


def test_the_plain_envelope_keeps_its_format(tmp_path):
    result = runner.invoke(
        app,
        ["envelope", "--winds", "0:10:2", "--torques", "0:1000:2", "--loads", "0t",
         "--no-liftoff", "--json", "--out", str(tmp_path / "e.png")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert "min_wheel_load_ratio" in data and "boundary" not in data


@pytest.mark.parametrize(
    "args",
    [
        ["--directions", "0"],
        ["--max-wind", "-3"],
        ["--criteria", "tipping"],
        ["--criteria", ","],
        ["--load", "20x"],
        ["--load", "20"],
        ["--torque", "-5"],
        ["--trolley-at", "99"],
    ],
)
def test_bad_input_is_a_one_line_error(tmp_path, args):
    result = runner.invoke(
        app, ["envelope", "--whole-crane", *args, "--out", str(tmp_path / "x.png")]
    )
    assert result.exit_code == 2, result.output
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:")
    assert args[0] in lines[0]


def test_a_stricter_wheel_alarm_makes_the_trolley_wheel_bind(tmp_path):
    from cranesense.cli.envelope_whole import trolley_unsafe
    from cranesense.physics.simulation import on_open_rails, simulate_batch
    from cranesense.scenario import ramp_scenario
    from cranesense.spec import load_crane

    preset = Path(__file__).parents[2] / "src" / "cranesense" / "spec" / "presets"
    text = (preset / "hydropower-150t.toml").read_text()
    for name, old, new in (("warning", "0.10", "0.02"), ("alarm", "0.20", "0.04")):
        text = text.replace(
            f"wheel_load_{name} = {{ value = {old}", f"wheel_load_{name} = {{ value = {new}"
        )
    strict = tmp_path / "strict.toml"
    strict.write_text(text)
    data = _run(tmp_path, "--crane", str(strict), "--directions", "1", "--max-wind", "20")
    row = data["boundary"][0]
    assert row["binding"] == "trolley_wheel"
    onset = row["wind_speed"]
    assert onset < row["onsets"]["trolley_slide"]
    # the onset's run is DANGER and one tolerance (0.5 m/s) below it is not
    spec = load_crane(strict)
    runs = [ramp_scenario(v, data["trolley_torque"], 20000.0, 0.0) for v in (onset, onset - 0.5)]
    unsafe = trolley_unsafe(spec)
    assert [unsafe(r) for r in simulate_batch(runs, on_open_rails(spec))] == [True, False]
