"""``cranesense assess``: JSON and table output, consistent with ``assess_frame``."""

import json
import subprocess

import numpy as np
import pytest

from cranesense.cli.main import app
from cranesense.safety import Verdict, assess_frame
from cranesense.spec import WHEELS, CraneSpec
from cranesense.store import read_run, write_run

KEYS = (
    "verdict", "nominal_wheel_load", "wheel_load_min", "wheel_load_change_max",
    "lateral_offset_max", "vertical_lift_max", "reasons",
)  # fmt: skip


def _direct(path):
    channels, metadata = read_run(path)
    crane = CraneSpec.model_validate(json.loads(metadata["cranesense.crane"]))
    nominal = json.loads(metadata["cranesense.nominal_wheel_load"])
    return assess_frame(channels, nominal, crane.safety)


def test_json_has_the_keys_and_agrees_with_assess_frame(runner, short_run):
    result = runner.invoke(app, ["assess", str(short_run), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert set(KEYS) <= set(data)
    assert data["verdict"] in {v.value for v in Verdict}
    for key in ("nominal_wheel_load", "wheel_load_min", "wheel_load_change_max"):
        assert sorted(data[key]) == sorted(WHEELS)
    expected = _direct(short_run).to_json()
    assert {k: data[k] for k in expected} == expected
    assert data["scenario"] == "calm-short" and data["crane"] == "hydropower-150t"


def test_table_names_the_indicators_and_the_verdict(runner, short_run):
    result = runner.invoke(app, ["assess", str(short_run)])
    assert result.exit_code == 0, result.output
    verdict = _direct(short_run).verdict.value
    assert f"verdict: {verdict}" in result.stdout
    labels = ["lateral offset [mm]", "vertical lift [mm]", *(f"wheel load {w} [N]" for w in WHEELS)]
    for label in labels:
        assert label in result.stdout
    assert "advisory" in result.stdout


@pytest.fixture
def overloaded_run(tmp_path, short_run):
    """The short run with the FR wheel 30% over nominal from t = 1 s: an alarm."""
    channels, metadata = read_run(short_run)
    nominal = json.loads(metadata["cranesense.nominal_wheel_load"])
    late = channels["time"] >= 1.0
    channels["wheel_load_FR"] = np.where(late, 1.3 * nominal["FR"], channels["wheel_load_FR"])
    return write_run(tmp_path / "overloaded.parquet", channels, metadata)


def test_a_danger_run_exits_zero_and_names_the_wheel(runner, overloaded_run):
    as_json = runner.invoke(app, ["assess", str(overloaded_run), "--json"])
    assert as_json.exit_code == 0, as_json.output
    data = json.loads(as_json.stdout)
    assert data["verdict"] == "DANGER"
    fired = {(r["criterion"], r["wheel"]) for r in data["reasons"]}
    assert ("wheel_load_alarm", "FR") in fired
    assert data["wheel_load_change_max"]["FR"] == pytest.approx(0.3)

    table = runner.invoke(app, ["assess", str(overloaded_run)])
    assert table.exit_code == 0
    fr_row = next(line for line in table.stdout.splitlines() if "wheel load FR" in line)
    assert "wheel_load_alarm" in fr_row and "+30.0%" in fr_row
    assert "verdict: DANGER" in table.stdout


def test_installed_console_script_assesses_a_run(cranesense_exe, short_run):
    proc = subprocess.run(
        [cranesense_exe, "assess", str(short_run), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["verdict"] == _direct(short_run).verdict.value
