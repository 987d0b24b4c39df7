"""``cranesense stability`` end to end: the JSON contract, the plot, one-line errors."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cranesense.cli.main import app
from tests.service_process import LIGHT_PORTAL, light_storm_across

runner = CliRunner()
LIGHT = LIGHT_PORTAL
CRITICAL = (
    "overturn_across_rails",
    "overturn_along_rails",
    "slide_braked",
    "slide_clamped",
    "trolley_slide_braked",
)


def test_json_contract_for_the_preset_with_its_gate(tmp_path):
    png = tmp_path / "stability.png"
    result = runner.invoke(
        app, ["stability", "--load", "20t", "--trolley-at", "4", "--json", "--out", str(png)]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert set(data["corner_loads"]) == {"A1", "A2", "B1", "B2"}
    assert set(CRITICAL) == set(data["critical_wind"])
    assert data["payload_mass"] == 21500.0  # gate and lifting beam
    assert data["trolley_position"] == 4.0
    loads = data["corner_loads"]
    assert loads["B1"] > loads["A1"] and loads["B1"] == loads["B2"]
    assert sum(loads.values()) == pytest.approx(data["weight"])
    cw = data["critical_wind"]
    assert cw["slide_braked"] < cw["slide_clamped"]
    assert cw["overturn_across_rails"] > 60.0  # far beyond any storm
    assert png.stat().st_size > 10_000 and data["figure"] == str(png)


def test_text_output_for_the_light_crane(tmp_path):
    result = runner.invoke(
        app, ["stability", "--crane", str(LIGHT), "--out", str(tmp_path / "s.png")]
    )
    assert result.exit_code == 0, result.output
    assert "portal tips across the rails" in result.stdout
    assert "24.7 m/s" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--trolley-at", "7"], "--trolley-at = 7 m is outside the trolley's travel range"),
        (["--load", "-3t"], "--load = '-3t'"),
        (["--max-wind", "-1"], "--max-wind = -1.0"),
        (["--crane", "hydropower-9000t"], "neither a preset"),
    ],
)
def test_bad_input_fails_with_one_line(args, message):
    result = runner.invoke(app, ["stability", "--no-plot", *args])
    assert result.exit_code == 2
    assert message in result.stderr and result.stderr.count("\n") == 1


STORM = light_storm_across(duration=120.0, peak=30.0, output_rate=10.0)


def test_assess_judges_the_light_cranes_storm_danger_by_corner_lift_off(tmp_path):
    scenario = tmp_path / "light-storm.toml"
    scenario.write_text(STORM)
    run = tmp_path / "run.parquet"
    result = runner.invoke(
        app, ["simulate", str(scenario), "--crane", str(LIGHT), "--out", str(run)]
    )
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["assess", str(run), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["verdict"] == "DANGER"
    lifted = {r["wheel"] for r in data["reasons"] if r["criterion"] == "corner_lift_off"}
    assert lifted == {"A1", "A2"}
    assert data["storm"]["portal"]["stability_margin_min"] <= 1.0
    # beside the trolley's own criteria, which stay as they are
    assert "brake_margin" in {r["criterion"] for r in data["reasons"]}
