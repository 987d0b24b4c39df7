"""A chunk of runs: results independent of the chunk, failures isolated."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from cranesense.doe import runner
from cranesense.doe.runner import (
    INPUT_CHANNELS,
    OUTPUT_CHANNELS,
    ChunkTask,
    ModelUnavailable,
    model_function,
    run_chunk,
)
from cranesense.physics.simulation import simulate

from .conftest import SHORT


def _task(design, crane, runs):
    return ChunkTask(tuple(runs), tuple(design.point(r) for r in runs), crane, "reduced", SHORT)


def _table(result) -> pa.Table:
    return pa.ipc.open_file(pa.BufferReader(result.data)).read_all()


def _rows(table: pa.Table, run: int) -> pa.Table:
    runs = table.column("run").to_numpy()
    return table.filter(pa.array(runs == run))


def test_a_runs_result_does_not_depend_on_its_chunk(small_design, crane):
    together = _table(run_chunk(_task(small_design, crane, range(6))))
    for run in (0, 4):
        alone = _table(run_chunk(_task(small_design, crane, [run])))
        assert _rows(together, run).equals(alone)


def test_chunk_has_the_table1_inputs_and_the_six_outputs(small_design, crane):
    result = run_chunk(_task(small_design, crane, [2, 3]))
    table = _table(result)
    for name in ("run", "time", *INPUT_CHANNELS, *OUTPUT_CHANNELS):
        assert name in table.column_names, name
    assert table.num_rows == result.samples == 2 * 21  # 2 s at 10 Hz, both ends
    assert set(table.column("run").to_pylist()) == {2, 3}
    point = small_design.point(3)
    rows = _rows(table, 3)
    # payload_mass is what hangs on the rope, as in a `cranesense simulate` run file
    assert rows.column("payload_mass")[0].as_py() == point["payload_mass"] + 1500.0
    assert rows.column("wind_direction")[0].as_py() == point["wind_direction"]
    assert result.failed == {}
    assert set(result.scenarios) == {2, 3}


def test_saved_scenario_resimulates_to_the_same_rows(small_design, crane, tmp_path):
    from cranesense.spec import load_scenario

    result = run_chunk(_task(small_design, crane, [5]))
    path = tmp_path / "run-00005.toml"
    path.write_text(result.scenarios[5])
    again = simulate(load_scenario(path), crane)
    rows = _table(result)
    for name, values in again.channels.items():
        np.testing.assert_array_equal(rows.column(name).to_numpy(), values, err_msg=name)


def test_a_failing_run_costs_only_itself(small_design, crane, monkeypatch):
    real = runner.simulate_runs

    def flaky(model, scenarios, crane_):
        if any(s.name == "run-00002" for s in scenarios):
            raise RuntimeError("solver\nexploded")
        return real(model, scenarios, crane_)

    monkeypatch.setattr(runner, "simulate_runs", flaky)
    result = run_chunk(_task(small_design, crane, range(4)))
    assert result.failed == {2: "RuntimeError: solver exploded"}
    assert set(_table(result).column("run").to_pylist()) == {0, 1, 3}
    assert 2 in result.scenarios  # still saved, to re-run it alone
    assert np.isfinite(list(result.nominal[2].values())).all()


def test_a_diverged_run_is_reported_with_its_time(small_design, crane, monkeypatch):
    real = runner.simulate_runs

    def diverging(model, scenarios, crane_):
        results = real(model, scenarios, crane_)
        results[0].channels["theta"][5:] = np.nan
        return results

    monkeypatch.setattr(runner, "simulate_runs", diverging)
    result = run_chunk(_task(small_design, crane, [1, 2]))
    assert result.failed == {1: "diverged at t = 0.500 s (non-finite state)"}


def test_unknown_and_missing_models_fail_clearly():
    with pytest.raises(ModelUnavailable, match="unknown model"):
        model_function("rigid")
    try:
        import cranesense.prototype  # noqa: F401
    except ImportError:
        with pytest.raises(ModelUnavailable, match="prototype is not available"):
            model_function("prototype")


def test_the_prototype_runs_do_not_depend_on_their_chunk(small_design, crane):
    pytest.importorskip("cranesense.prototype")
    options = SHORT.__class__(duration=1.0, output_rate=10.0)

    def task(runs):
        points = tuple(small_design.point(r) for r in runs)
        return ChunkTask(tuple(runs), points, crane, "prototype", options)

    together = run_chunk(task([0, 1, 2]))
    alone = run_chunk(task([1]))
    assert together.failed == {} and alone.failed == {}
    assert _rows(_table(together), 1).equals(_table(alone))
