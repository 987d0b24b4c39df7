"""``cranesense doe`` and ``cranesense doe-report`` end to end, and their one-line errors."""

from __future__ import annotations

import json
import socket
import subprocess
import time

import pyarrow.parquet as pq
import pytest

from cranesense.cli.main import app
from cranesense.doe import runner

FAST = ["--duration", "1", "--output-rate", "10", "--workers", "1"]


def _one_error_line(result, code: int = 2) -> str:
    assert result.exit_code == code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in result.output
    return lines[0]


@pytest.fixture(scope="module")
def lhs_dataset(tmp_path_factory, runner_):
    out = tmp_path_factory.mktemp("doe") / "lhs"
    result = runner_.invoke(
        app, ["doe", "lhs", "--runs", "8", "--seed", "3", "--out", str(out), *FAST]
    )
    assert result.exit_code == 0, result.output
    assert "wrote" in result.stdout and "8 runs (0 failed)" in result.stdout
    return out


@pytest.fixture(scope="module")
def runner_():
    from typer.testing import CliRunner

    return CliRunner()


def test_doe_lhs_writes_the_dataset_folder(lhs_dataset):
    names = {p.name for p in lhs_dataset.iterdir()}
    assert names == {"manifest.json", "design.parquet", "timeseries.parquet", "scenarios"}
    manifest = json.loads((lhs_dataset / "manifest.json").read_text())
    assert manifest["complete"] and manifest["runs"] == 8 and manifest["seed"] == 3
    assert pq.read_table(lhs_dataset / "design.parquet").num_rows == 8
    assert pq.read_table(lhs_dataset / "timeseries.parquet").num_rows == 8 * 11


def test_doe_paper_has_48_runs(runner_, tmp_path):
    out = tmp_path / "paper"
    result = runner_.invoke(app, ["doe", "paper", "--out", str(out), *FAST])
    assert result.exit_code == 0, result.output
    design = pq.read_table(out / "design.parquet")
    assert design.num_rows == 48
    assert sorted(set(design.column("wind_speed").to_pylist())) == [
        9.2,
        12.3,
        15.5,
        19.0,
        22.5,
        26.5,
        30.5,
        35.0,
    ]


def test_rerun_of_a_complete_dataset_does_nothing(runner_, lhs_dataset):
    before = (lhs_dataset / "timeseries.parquet").stat().st_mtime_ns
    result = runner_.invoke(
        app, ["doe", "lhs", "--runs", "8", "--seed", "3", "--out", str(lhs_dataset), *FAST]
    )
    assert result.exit_code == 0, result.output
    assert "complete already" in result.stdout
    assert (lhs_dataset / "timeseries.parquet").stat().st_mtime_ns == before


def test_another_seed_into_the_same_folder_is_refused(runner_, lhs_dataset):
    result = runner_.invoke(
        app, ["doe", "lhs", "--runs", "8", "--seed", "4", "--out", str(lhs_dataset), *FAST]
    )
    line = _one_error_line(result)
    assert "holds another dataset" in line and "design.seed = 3 there, 4 asked" in line


def test_doe_report_writes_pca_and_plots(runner_, lhs_dataset, tmp_path):
    out = tmp_path / "report"
    result = runner_.invoke(app, ["doe-report", str(lhs_dataset), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "explained variance" in result.stdout and "loadings" in result.stdout
    assert "components explain 95%" in result.stdout
    for name in ("scree.png", "loadings.png", "design.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    pca = json.loads((out / "pca.json").read_text())
    assert abs(sum(pca["explained_variance_ratio"]) - 1.0) < 1e-9
    # the gantry stands braked and the hoist still: those channels carry nothing
    assert {"gantry_speed", "gantry_torque", "hoist_speed"} <= set(pca["constant_channels"])
    assert set(pca["loadings"]["PC1"]) == set(pca["channels"])


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


BAD = {
    "min above max": (["lhs", "--runs", "4", "--range", "wind_speed=35:9.2"], "greater than MAX"),
    "zero runs": (["lhs", "--runs", "0"], "at least one run"),
    "unknown design": (["sobol", "--runs", "4"], "unknown design 'sobol'"),
    "unknown factor": (["lhs", "--runs", "4", "--range", "gust=1:2"], "unknown factor"),
    "no workers": (["lhs", "--runs", "4", "--workers", "0"], "--workers 0"),
    "unknown model": (["lhs", "--runs", "4", "--model", "rigid"], "unknown model"),
    "bad turbulence": (["lhs", "--runs", "4", "--turbulence", "gusty"], "wind.turbulence"),
    "scheduler without a port": (
        ["lhs", "--runs", "4", "--scheduler", "localhost"],
        "--scheduler localhost: give an address like tcp://host:8786",
    ),
    "scheduler port out of range": (
        ["lhs", "--runs", "4", "--scheduler", "tcp://127.0.0.1:99999"],
        "--scheduler tcp://127.0.0.1:99999",
    ),
    "scheduler scheme": (["lhs", "--runs", "4", "--scheduler", "udp://h:1"], "udp://h:1"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_line_and_writes_nothing(runner_, tmp_path, case):
    args, needle = BAD[case]
    out = tmp_path / "ds"
    result = runner_.invoke(app, ["doe", *args, "--out", str(out), "--duration", "1"])
    assert needle in _one_error_line(result)
    assert not out.exists()


def test_unreachable_scheduler_is_one_line_and_ends_by_itself(runner_, tmp_path):
    out = tmp_path / "ds"
    start = time.monotonic()
    result = runner_.invoke(
        app,
        [
            "doe",
            "lhs",
            "--runs",
            "4",
            "--out",
            str(out),
            "--scheduler",
            f"tcp://127.0.0.1:{_closed_port()}",
            "--connect-timeout",
            "2",
            "--duration",
            "1",
        ],
    )
    line = _one_error_line(result)
    assert "cannot reach the Dask scheduler" in line
    assert time.monotonic() - start < 30
    assert not out.exists()


def test_a_failed_run_is_listed_with_its_design_point(runner_, tmp_path, monkeypatch):
    real = runner.simulate_runs

    def flaky(model, scenarios, crane):
        if any(s.name == "run-00002" for s in scenarios):
            raise RuntimeError("contact solver gave up")
        return real(model, scenarios, crane)

    monkeypatch.setattr(runner, "simulate_runs", flaky)
    out = tmp_path / "ds"
    result = runner_.invoke(app, ["doe", "lhs", "--runs", "4", "--out", str(out), *FAST])
    assert result.exit_code == 1, result.output
    assert "4 runs (1 failed)" in result.stdout
    assert "run 2 failed (trolley_torque = " in result.stdout
    assert "RuntimeError: contact solver gave up" in result.stdout
    assert json.loads((out / "manifest.json").read_text())["failed"][0]["run"] == 2


def test_interrupted_then_resumed(runner_, tmp_path, monkeypatch):
    real = runner.simulate_runs

    def interrupt(model, scenarios, crane):
        if any(s.name == "run-00004" for s in scenarios):
            raise KeyboardInterrupt
        return real(model, scenarios, crane)

    monkeypatch.setattr(runner, "simulate_runs", interrupt)
    out = tmp_path / "ds"
    args = ["doe", "lhs", "--runs", "8", "--out", str(out), "--batch", "2", *FAST]
    line = _one_error_line(runner_.invoke(app, args), code=130)
    assert "interrupted" in line and "resume" in line
    assert not (out / "manifest.json").exists()
    report = runner_.invoke(app, ["doe-report", str(out)])
    assert "not a complete dataset (unfinished" in _one_error_line(report)
    monkeypatch.setattr(runner, "simulate_runs", real)
    result = runner_.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "4 were written before" in result.stdout


def test_doe_report_of_a_missing_folder(runner_, tmp_path):
    result = runner_.invoke(app, ["doe-report", str(tmp_path / "nothing")])
    assert "no such dataset folder" in _one_error_line(result)


def test_console_script_with_two_workers(cranesense_exe, tmp_path):
    out = tmp_path / "ds"
    proc = subprocess.run(
        [
            cranesense_exe,
            "doe",
            "lhs",
            "--runs",
            "6",
            "--out",
            str(out),
            "--workers",
            "2",
            "--duration",
            "1",
            "--output-rate",
            "10",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "on 2 local processes" in proc.stdout
    assert json.loads((out / "manifest.json").read_text())["complete"] is True
