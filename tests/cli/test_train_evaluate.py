"""``cranesense train`` and ``cranesense evaluate`` end to end on a tiny dataset."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from cranesense.cli.main import app
from tests.surrogate.datasets import PAPER_BOUNDS, lhs, write_dataset

runner = CliRunner()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("train-cli")
    ds = write_dataset(root / "ds", lhs(10, PAPER_BOUNDS, seed=5), duration=3.0, output_rate=20.0)
    other = write_dataset(
        root / "other", lhs(3, PAPER_BOUNDS, seed=6), duration=3.0, output_rate=20.0, seed=6
    )
    return root, ds, other


@pytest.fixture(scope="module")
def trained(data):
    root, ds, _ = data
    out = root / "model"
    args = ["train", str(ds), "--preset", "fast", "--features", "doe3", "--out", str(out)]
    tiny = ["--lstm-size", "12", "--gru-size", "6", "--dropout", "0.3"]
    result = runner.invoke(app, [*args, *tiny, "--iterations", "20", "--mc-samples", "4", "--json"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout)


def test_train_writes_a_model_and_reports_held_out_metrics(trained):
    out, report = trained
    assert (out / "model.json").is_file() and (out / "step.onnx").is_file()
    assert report["scope"] == "held-out runs" and report["n_runs"] == 2
    assert report["training"]["iterations"] == 20
    assert set(report["outputs"]) >= {"wheel_load_FL", "lateral_offset", "vertical_lift"}
    assert report["outputs"]["vertical_lift"]["r2"] is None
    meta = json.loads((out / "model.json").read_text())
    assert meta["features"] == ["trolley_torque", "payload_mass", "wind_speed"]
    assert meta["architecture"]["lstm_size"] == 12 and meta["architecture"]["dropout"] == 0.3
    assert json.loads((out / "metrics.json").read_text())["n_runs"] == 2


def test_evaluate_json_on_held_out_and_on_unseen_data(trained, data, tmp_path):
    out, report = trained
    _, ds, other = data
    plots = tmp_path / "figs"
    args = ["evaluate", str(out), str(ds), "--json", "--mc-samples", "4", "--plots", str(plots)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    ev = json.loads(result.stdout)
    assert ev["scope"] == "held-out runs" and ev["n_runs"] == 2
    fl = ev["outputs"]["wheel_load_FL"]
    assert set(fl) >= {"r2", "rmse", "max_error"}
    assert fl["rmse"] == pytest.approx(report["outputs"]["wheel_load_FL"]["rmse"])
    assert set(ev["pooled"]) >= {"r2", "rmse", "max_error"}
    assert (plots / "surrogate-worst.png").stat().st_size > 10_000
    assert (plots / "surrogate-median.png").is_file()
    unseen = runner.invoke(app, ["evaluate", str(out), str(other), "--json", "--mc-samples", "0"])
    assert unseen.exit_code == 0, unseen.output
    assert json.loads(unseen.stdout)["n_runs"] == 3  # all its runs
    assert (out / "evaluation" / "surrogate-worst.png").is_file()


def test_evaluate_table(trained, data):
    out, _ = trained
    result = runner.invoke(app, ["evaluate", str(out), str(data[1]), "--mc-samples", "0"])
    assert result.exit_code == 0, result.output
    assert "wheel_load_RR" in result.stdout and "lift-off" in result.stdout


def _error_line(result):
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


def test_user_mistakes_are_one_line_errors(trained, data, tmp_path):
    out, _ = trained
    _, ds, _ = data
    r = runner.invoke(app, ["train", str(ds), "--preset", "huge", "--out", str(tmp_path / "m")])
    assert r.exit_code == 2 and "choose one of fast, paper" in _error_line(r)
    r = runner.invoke(app, ["train", str(tmp_path / "none"), "--out", str(tmp_path / "m")])
    assert r.exit_code == 2 and "no such dataset folder" in _error_line(r)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("keep me")
    r = runner.invoke(app, ["train", str(ds), "--out", str(tmp_path / "busy")])
    assert r.exit_code == 2 and "not empty" in _error_line(r)
    r = runner.invoke(app, ["train", str(ds), "--impacts", "sometimes", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--impacts 'sometimes': choose one of keep, cut" in _error_line(r)
    r = runner.invoke(app, ["train", str(ds), "--sway-inputs", "maybe", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "choose one of auto, on, off" in _error_line(r)
    args = ["train", str(ds), "--features", "doe3", "--sway-inputs", "on", "--out", str(tmp_path)]
    r = runner.invoke(app, args)
    assert r.exit_code == 2 and "--features doe3 lacks wind_direction" in _error_line(r)
    r = runner.invoke(app, ["evaluate", str(tmp_path / "nomodel"), str(ds)])
    assert r.exit_code == 2 and "no such model folder" in _error_line(r)
    weights = out / "weights.safetensors"
    good = weights.read_bytes()
    try:
        weights.write_bytes(good[:-10])
        r = runner.invoke(app, ["evaluate", str(out), str(ds)])
        assert r.exit_code == 2 and "corrupt" in _error_line(r)
    finally:
        weights.write_bytes(good)
