"""``cranesense fusion-eval``: a short settlement run end to end, and its user errors."""

from __future__ import annotations

import json

import pytest

from cranesense.cli.main import app
from cranesense.surrogate import FEATURE_SETS, OUTPUTS, SurrogateRegressor, read_dataset, save_model
from tests.surrogate.datasets import PAPER_BOUNDS, lhs, write_dataset


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("fusion-cli")
    write_dataset(root / "data", lhs(6, PAPER_BOUNDS, seed=4), duration=3.0, output_rate=50.0)
    data = read_dataset(root / "data", (*FEATURE_SETS["table1"], *OUTPUTS))
    model = SurrogateRegressor(
        lstm_size=8, gru_size=4, batch_size=4, chunk_length=50, n_threads=1, max_iter=3
    ).fit(data)
    save_model(model, root / "model")
    return root


def test_settlement_run_prints_the_json_figures_and_writes_the_plot(runner, model_dir, tmp_path):
    png = tmp_path / "f.png"
    res = runner.invoke(
        app,
        [
            "fusion-eval",
            "--fault",
            "settlement=RL:0.005",
            "--duration",
            "30",
            "--onset",
            "10",
            "--speed",
            "0",
            "--model",
            str(model_dir / "model"),
            "--plot",
            str(png),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    for key in (
        "physics_error",
        "surrogate_error",
        "fused_error",
        "detected_at",
        "swapped_at",
        "false_alarms",
    ):
        assert key in out
    # 5 mm under one wheel moves every load by k delta / 4 = 76% of nominal
    assert 0.6 < out["physics_error"] < 0.9
    assert out["detected_at"] is not None and out["detected_at"] >= 10.0
    assert out["false_alarms"] == 0
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--fault", "settlement=XX:0.005"], "settlement"),
        (["--fault", "wobble=3"], "unknown fault"),
        (["--fault", "sensor=rail_gap_XX:stuck"], "the plant measures"),
        (["--onset", "100", "--duration", "50"], "onset"),
    ],
)
def test_user_mistakes_end_in_one_line(runner, model_dir, args, words):
    res = runner.invoke(app, ["fusion-eval", "--model", str(model_dir / "model"), *args])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and words in lines[0]


def test_a_missing_model_folder_is_one_line(runner, tmp_path):
    res = runner.invoke(app, ["fusion-eval", "--model", str(tmp_path / "none"), "--speed", "0"])
    assert res.exit_code == 2
    assert res.stderr.startswith("error:")
