"""Dataset folders: the same whatever ran them, resumable, never mixed."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from cranesense.doe import runner
from cranesense.doe.dataset import (
    DatasetError,
    DatasetWriter,
    generate_dataset,
    read_manifest,
)
from cranesense.doe.designs import make_design
from cranesense.doe.layout import WORK
from cranesense.doe.parallel import DaskCluster, InProcess, LocalPool
from cranesense.doe.runner import INPUT_CHANNELS, OUTPUT_CHANNELS

from .conftest import SHORT, dataset_files


@pytest.fixture(scope="module")
def reference(tmp_path_factory, small_design, crane):
    """The small design written in this process, uninterrupted."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    report = generate_dataset(out, small_design, crane, options=SHORT)
    assert report.simulated == 12 and not report.failed
    return out


def test_dataset_follows_the_format(reference, small_design):
    manifest = read_manifest(reference)
    assert manifest["complete"] is True and manifest["runs"] == 12
    assert manifest["design"]["name"] == "lhs" and manifest["seed"] == 7
    assert manifest["model"] == "reduced" and manifest["crane"] == "hydropower-150t"
    assert len(manifest["spec_hash"]) == 64 and manifest["failed"] == []
    assert manifest["output_rate"] == 10.0 and manifest["duration"] == 2.0
    assert {"cranesense", "numpy", "numba"} <= set(manifest["versions"])
    design = pq.read_table(reference / "design.parquet")
    assert design.column_names[:7] == [
        "run",
        "trolley_torque",
        "payload_mass",
        "wind_speed",
        "wind_direction",
        "seed",
        "rope_length",
    ]
    assert design.column("run").to_pylist() == list(range(12))
    assert set(design.column("status").to_pylist()) == {"ok"}
    np.testing.assert_array_equal(
        design.column("wind_speed").to_numpy(), small_design.points["wind_speed"]
    )
    assert (design.column("nominal_wheel_load_FL").to_numpy() > 0).all()
    ts = pq.read_table(reference / "timeseries.parquet")
    assert ts.column_names[:2] == ["run", "time"]
    assert {*INPUT_CHANNELS, *OUTPUT_CHANNELS} <= set(ts.column_names)
    runs = ts.column("run").to_numpy()
    assert np.all(np.diff(runs) >= 0) and ts.num_rows == 12 * 21
    assert sorted((reference / "scenarios").iterdir())[0].name == "run-00000.toml"
    assert len(list((reference / "scenarios").iterdir())) == 12
    assert not (reference / WORK).exists()


def test_two_local_workers_write_the_same_dataset(reference, tmp_path, small_design, crane):
    with LocalPool(2) as pool:
        report = generate_dataset(
            tmp_path / "ds", small_design, crane, options=SHORT, executor=pool
        )
    assert report.simulated == 12
    assert dataset_files(tmp_path / "ds") == dataset_files(reference)


def test_a_dask_cluster_writes_the_same_dataset(reference, tmp_path, small_design, crane):
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        with DaskCluster(cluster.scheduler_address, timeout=10) as dask:
            assert dask.slots == 2
            generate_dataset(
                tmp_path / "ds", small_design, crane, options=SHORT, executor=dask, batch=2
            )
    assert dataset_files(tmp_path / "ds") == dataset_files(reference)


def test_interrupted_run_resumes_to_the_same_dataset(
    reference, tmp_path, small_design, crane, monkeypatch
):
    real = runner.simulate_runs
    calls: list[list[str]] = []

    def killed_in_run_7(model, scenarios, crane_):
        calls.append([s.name for s in scenarios])
        if any(s.name == "run-00007" for s in scenarios):
            raise KeyboardInterrupt  # as if the user hit Ctrl-C half way
        return real(model, scenarios, crane_)

    monkeypatch.setattr(runner, "simulate_runs", killed_in_run_7)
    out = tmp_path / "ds"
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(out, small_design, crane, options=SHORT, batch=3)
    # nothing presented as complete
    assert not (out / "manifest.json").exists() and not (out / "timeseries.parquet").exists()
    with pytest.raises(DatasetError, match="not a complete dataset"):
        read_manifest(out)
    monkeypatch.setattr(runner, "simulate_runs", real)
    report = generate_dataset(out, small_design, crane, options=SHORT, executor=InProcess())
    assert report.resumed == 6 and report.simulated == 6
    assert dataset_files(out) == dataset_files(reference)


def test_a_failed_run_is_reported_and_the_others_kept(tmp_path, small_design, crane, monkeypatch):
    real = runner.simulate_runs

    def flaky(model, scenarios, crane_):
        if any(s.name == "run-00004" for s in scenarios):
            raise FloatingPointError("step too large")
        return real(model, scenarios, crane_)

    monkeypatch.setattr(runner, "simulate_runs", flaky)
    report = generate_dataset(tmp_path / "ds", small_design, crane, options=SHORT)
    assert report.failed == {4: "FloatingPointError: step too large"}
    manifest = read_manifest(tmp_path / "ds")
    assert manifest["failed"][0]["run"] == 4
    assert manifest["failed"][0]["point"]["wind_speed"] == small_design.point(4)["wind_speed"]
    design = pq.read_table(tmp_path / "ds" / "design.parquet").column("status").to_pylist()
    assert design[4] == "failed: FloatingPointError: step too large"
    assert design.count("ok") == 11
    runs = set(pq.read_table(tmp_path / "ds" / "timeseries.parquet").column("run").to_pylist())
    assert runs == set(range(12)) - {4}


def test_a_complete_dataset_is_not_redone(reference, small_design, crane, monkeypatch):
    monkeypatch.setattr(runner, "simulate_runs", None)  # would fail if called
    before = dataset_files(reference)
    report = generate_dataset(reference, small_design, crane, options=SHORT)
    assert report.already_complete and report.simulated == 0
    assert dataset_files(reference) == before


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"seed": 8}, "design.seed"),
        ({"runs": 13}, "design.runs"),
        ({"ranges": ["wind_speed=10:20"]}, "design.ranges.wind_speed"),
    ],
)
def test_another_design_into_the_same_folder_is_refused(reference, crane, change, needle):
    args = {"runs": 12, "seed": 7} | change
    other = make_design("lhs", crane, **args)
    before = dataset_files(reference)
    with pytest.raises(DatasetError) as info:
        DatasetWriter(reference, other, crane, options=SHORT)
    assert needle in str(info.value) and "another dataset" in str(info.value)
    assert dataset_files(reference) == before


def test_another_crane_or_options_are_refused_while_unfinished(
    tmp_path, small_design, crane, monkeypatch
):
    def stop(model, scenarios, crane_):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "simulate_runs", stop)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(tmp_path / "ds", small_design, crane, options=SHORT)
    heavier = crane.with_values(trolley={"mass": 12000.0})
    with pytest.raises(DatasetError, match="spec_hash"):
        DatasetWriter(tmp_path / "ds", small_design, heavier, options=SHORT)
    with pytest.raises(DatasetError, match=r"scenario\.duration"):
        DatasetWriter(
            tmp_path / "ds",
            small_design,
            crane,
            options=SHORT.__class__(duration=3.0, output_rate=10.0),
        )


def test_a_foreign_folder_is_refused(tmp_path, small_design, crane):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="holds no cranesense dataset"):
        DatasetWriter(tmp_path, small_design, crane, options=SHORT)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_manifest_identity_is_json(reference):
    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["identity"]["design_digest"] and manifest["fingerprint"]


class _OtherMachine:
    """A cluster whose workers run another cranesense."""

    slots = 2
    label = "Dask cluster at tcp://127.0.0.1:1"
    shares_disk = False

    def map_unordered(self, fn, tasks):
        for _ in tasks:
            yield {"cranesense": "9.9.9", "model_digest": "0123456789abcdef"}


def test_workers_with_another_cranesense_are_refused(tmp_path, small_design, crane):
    writer = DatasetWriter(tmp_path / "ds", small_design, crane, options=SHORT)
    with pytest.raises(DatasetError, match=r"a worker has cranesense = '9\.9\.9'"):
        writer.run(_OtherMachine())
    assert not (tmp_path / "ds").exists()
