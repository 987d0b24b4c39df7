"""``cranesense envelope`` end to end."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from cranesense.cli.main import app

runner = CliRunner()


def test_envelope_json_and_figure(tmp_path):
    png = tmp_path / "env.png"
    result = runner.invoke(
        app,
        [
            "envelope",
            "--winds",
            "0:30:3",
            "--torques",
            "0:13000:2",
            "--loads",
            "20t",
            "--no-liftoff",
            "--json",
            "--out",
            str(png),
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["wind_speeds"] == [0.0, 15.0, 30.0]
    assert data["payload_masses"] == [20000.0]
    ratio = data["min_wheel_load_ratio"]
    assert len(ratio) == 1 and len(ratio[0]) == 3 and len(ratio[0][0]) == 2
    assert png.stat().st_size > 10_000


def test_envelope_table(tmp_path):
    result = runner.invoke(
        app,
        [
            "envelope",
            "--winds",
            "0:20:2",
            "--torques",
            "0:5000:2",
            "--loads",
            "0t",
            "--no-liftoff",
            "--out",
            str(tmp_path / "e.png"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "minimum wheel load / nominal" in result.stdout
    assert "gate 0 t" in result.stdout
    assert "5,000 N*m" in result.stdout


def test_bad_ranges_and_masses_are_one_line_errors(tmp_path):
    for args in (
        ["--winds", "30:10:3"],
        ["--winds", "-10:10:3"],
        ["--winds", "0:1e6:2"],
        ["--direction", "nan"],
        ["--torques", "a:b:c"],
        ["--loads", "20x"],
        ["--loads", "0t,20"],  # 20 t or 20 kg: the unit must be given
    ):
        result = runner.invoke(app, ["envelope", *args, "--out", str(tmp_path / "x.png")])
        assert result.exit_code == 2
        lines = [line for line in result.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error:")
        assert args[0] in lines[0]
