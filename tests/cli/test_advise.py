"""``cranesense advise`` end to end."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cranesense.cli.main import app

runner = CliRunner()
KEYS = ("max_trolley_torque", "max_gantry_torque", "max_speed", "stop_recommended", "reasons")


def test_paper_hazard_wind_recommends_stopping():
    result = runner.invoke(app, ["advise", "--wind", "27", "--load", "20t", "--json", "--no-plot"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert all(k in data for k in KEYS)
    assert data["stop_recommended"] is True
    assert data["reasons"][0].startswith("wind alarm")
    assert data["max_trolley_torque"] == 0.0
    assert data["details"]["method"] == "table"


def test_calm_advice_with_the_envelope_plot(tmp_path):
    png = tmp_path / "advise.png"
    result = runner.invoke(
        app, ["advise", "--wind", "5", "--load", "20t", "--direction", "90", "--out", str(png)]
    )
    assert result.exit_code == 0, result.output
    assert "may operate" in result.stdout
    assert png.stat().st_size > 10_000


def test_look_ahead_method_answers_directly():
    result = runner.invoke(
        app,
        ["advise", "--wind", "5", "--load", "0t", "--method", "lookahead", "--json", "--no-plot"],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["details"]["method"] == "lookahead"
    assert data["stop_recommended"] is False
    assert data["max_trolley_torque"] > 0.0


def test_bad_load_is_one_line_exit_2():
    result = runner.invoke(app, ["advise", "--wind", "22", "--load", "20x", "--no-plot"])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --load = '20x'")
