"""``cranesense simulate --model prototype``: the reduced model's run file, from MuJoCo."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from cranesense.cli.main import app
from cranesense.prototype.portal import PORTAL_CHANNELS
from cranesense.store import read_run

SCENARIO = """
name = "short"
duration = 1.0
seed = 3
[payload]
mass = 20000.0
rope_length = 12.0
[trolley]
torque = [[0.0, 0.0], [1.0, 6000.0]]
[wind]
mean_speed = 12.0
turbulence = "kaimal"
intensity = 0.1
"""


def test_prototype_writes_the_reduced_models_columns(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(SCENARIO)
    runner = CliRunner()
    files = {}
    for model in ("reduced", "prototype"):
        out = tmp_path / f"{model}.parquet"
        result = runner.invoke(
            app, ["simulate", str(scenario), "--model", model, "--out", str(out)]
        )
        assert result.exit_code == 0, result.output
        assert "101 samples" in result.stdout
        files[model] = read_run(out)
    (reduced, meta_r), (proto, meta_p) = files["reduced"], files["prototype"]
    # the same columns; the portal's too, once the reduced model has them
    assert [c for c in proto if c not in PORTAL_CHANNELS] == [
        c for c in reduced if c not in PORTAL_CHANNELS
    ]
    assert set(PORTAL_CHANNELS) <= set(proto)
    assert meta_p["cranesense.model"] == "prototype" and meta_r["cranesense.model"] == "reduced"
    assert meta_p["cranesense.nominal_wheel_load"] == meta_r["cranesense.nominal_wheel_load"]
    np.testing.assert_allclose(proto["time"], reduced["time"], atol=1e-9)
    nominal = 79_973.0
    diff = proto["wheel_load_RL"] - reduced["wheel_load_RL"]
    assert np.sqrt(np.mean(diff**2)) < 0.02 * nominal


def test_unknown_model_is_a_one_line_usage_error(tmp_path):
    result = CliRunner().invoke(app, ["simulate", "calm", "--model", "recurdyn"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --model 'recurdyn'")
    assert not list(tmp_path.iterdir())
