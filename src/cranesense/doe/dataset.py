"""Turning a design of experiments into a training dataset folder (``docs/dataset.md``).

Runs are simulated in chunks; each finished chunk is committed under ``DATASET_DIR/.work/``
(its time series as an Arrow file, then a JSON record that makes it count), so an interrupted
generation resumes from the chunks already committed. At the end the parts are consolidated
into ``timeseries.parquet``, the design with each run's status goes to ``design.parquet`` and
``manifest.json`` is written last, atomically, with ``"complete": true``.

A run's result depends only on (crane, its scenario): not on the chunk, the worker or the
order, so a dataset is the same whatever ran it (on one kind of CPU).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import importlib.metadata
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import cranesense
from cranesense.doe.designs import Design
from cranesense.doe.layout import (
    DESIGN_FILE,
    MANIFEST,
    PARTS,
    SCENARIOS,
    TIMESERIES,
    WORK,
    atomic,
    part_stem,
    write_json,
)
from cranesense.doe.parallel import ExecutionError, Executor, InProcess
from cranesense.doe.runner import (
    GANTRY_CHANNELS,
    INPUT_CHANNELS,
    OUTPUT_CHANNELS,
    RUN,
    ChunkResult,
    ChunkTask,
    ModelUnavailable,
    RunOptions,
    model_digest,
    model_function,
    point_scenario,
    run_chunk,
    worker_identity,
)
from cranesense.doe.space import DESIGN_COLUMNS, FACTORS, SEED, DesignError
from cranesense.spec import WHEELS, CraneSpec, SpecError

FORMAT = 1
"""Version of the dataset folder format."""
MAX_CHUNK_SAMPLES = 1_000_000
"""Most samples in one chunk (about 250 MB of float64 columns): long runs make small chunks."""
MAX_BATCH = 32
"""Most runs in one chunk: big enough to keep the compiled batch loop busy, small enough to
lose little on an interruption and to balance the workers."""
ROW_GROUP = 65536
"""Rows per Parquet row group of ``timeseries.parquet``, at fixed run-order boundaries."""
DICTIONARY_COLUMNS: tuple[str, ...] = (
    RUN,
    "time",
    "payload_mass",
    "wind_direction",
    "rope_length",
    "hoist_speed",
    "gantry_y",
    "gantry_speed",
    "gantry_torque",
)
"""Columns that repeat within or across runs: dictionary-encoded. Trying it on the others (the
Parquet default) costs more time than it saves space."""
STATUS_OK = "ok"


class DatasetError(ValueError):
    """A dataset folder that cannot be written or read as asked; one line for the user."""


@dataclass
class DatasetReport:
    """What a generation did."""

    path: Path
    runs: int
    simulated: int = 0
    resumed: int = 0
    failed: dict[int, str] = field(default_factory=dict)
    samples: int = 0
    simulate_time: float = 0.0
    wall_time: float = 0.0
    already_complete: bool = False


ProgressFn = Callable[[int, int], None]
"""Called with (runs done, runs in the design), first before any new run is simulated."""


def identity(design: Design, crane: CraneSpec, model: str, options: RunOptions) -> dict[str, Any]:
    """Everything that decides a dataset's content; two generations with equal identities
    write the same dataset."""
    return {
        "format": FORMAT,
        "design": design.to_json(),
        "design_digest": design.digest(),
        "model": model,
        "model_digest": model_digest(model),
        "crane": crane.name,
        "spec_hash": crane.spec_hash(),
        "scenario": options.to_json(),
        "cranesense": cranesense.__version__,
    }


def fingerprint(ident: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()


class DatasetWriter:
    """Plans and writes one dataset folder.

    The constructor checks everything it can without writing (the model loads, the design's
    first scenario is valid, the folder is new, empty or this very dataset) and raises
    :class:`DatasetError` otherwise; :meth:`run` simulates and writes.

    Parameters
    ----------
    out
        The dataset folder.
    design, crane, model, options
        What to simulate and how a design point becomes a scenario.
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        design: Design,
        crane: CraneSpec,
        model: str = "reduced",
        options: RunOptions | None = None,
    ) -> None:
        self.out = Path(out)
        self.design = design
        self.crane = crane
        self.model = model
        self.options = options if options is not None else RunOptions()
        if len(design) < 1:
            raise DatasetError("the design has no runs")
        try:
            model_function(model)
        except ModelUnavailable as exc:
            raise DatasetError(str(exc)) from None
        try:
            point_scenario(0, design.point(0), self.options)
        except SpecError as exc:
            raise DatasetError(
                f"the scenario options do not make a valid scenario: {exc}"
            ) from None
        self.identity = identity(design, crane, model, self.options)
        self.fingerprint = fingerprint(self.identity)
        self.state = self._inspect()

    # ------------------------------------------------------------------ folder state
    def _inspect(self) -> str:
        """``new``, ``resume`` or ``complete``; refuses a folder holding something else."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise DatasetError(f"{out}: exists and is not a folder")
        if not out.exists():
            return "new"
        manifest = out / MANIFEST
        if manifest.exists():
            data = _read_json(manifest, f"{manifest}: not a readable dataset manifest")
            self._same_dataset(data.get("identity", {}), out)
            if data.get("complete") is True:
                return "complete"
        marker = out / WORK / "identity.json"
        if marker.exists():
            data = _read_json(marker, f"{marker}: unreadable; remove {out} and start again")
            self._same_dataset(data, out)
            return "resume"
        if any(out.iterdir()):
            raise DatasetError(
                f"{out}: not empty and holds no cranesense dataset; give a new or empty --out"
            )
        return "new"

    def _same_dataset(self, other: dict[str, Any], out: Path) -> None:
        if fingerprint(other) == self.fingerprint:
            return
        mine, theirs = _flatten(self.identity), _flatten(other)
        key = next((k for k in mine if mine.get(k) != theirs.get(k)), "format")
        raise DatasetError(
            f"{out}: holds another dataset ({key} = {_short(theirs.get(key))} there, "
            f"{_short(mine.get(key))} asked); give another --out or remove the folder"
        )

    # ------------------------------------------------------------------ generation
    def run(
        self,
        executor: Executor | None = None,
        batch: int | None = None,
        progress: ProgressFn | None = None,
    ) -> DatasetReport:
        """Simulate the runs not yet committed, then consolidate.

        ``executor`` must already be entered (default: this process). ``batch`` is the most
        runs per chunk (default: the runs spread over four chunks per worker, at most
        :data:`MAX_BATCH`).
        """
        start = time.perf_counter()
        n = len(self.design)
        report = DatasetReport(self.out, n)
        if self.state == "complete":
            shutil.rmtree(self.out / WORK, ignore_errors=True)
            manifest = _read_json(self.out / MANIFEST, "unreadable manifest")
            report.already_complete = True
            report.failed = {int(f["run"]): f["reason"] for f in manifest.get("failed", [])}
            report.samples = int(manifest.get("samples", 0))
            return report
        if batch is not None and batch < 1:
            raise DesignError(f"--batch {batch}: need at least one run per chunk")
        executor = executor if executor is not None else InProcess()
        if not executor.shares_disk:
            self._check_workers(executor)
        work = self.out / WORK
        parts = self.out / PARTS
        parts.mkdir(parents=True, exist_ok=True)
        (self.out / SCENARIOS).mkdir(exist_ok=True)
        write_json(work / "identity.json", self.identity)
        records = _committed(parts)
        done = {r for rec in records.values() for r in rec["runs"]}
        report.resumed = len(done)
        remaining = [r for r in range(n) if r not in done]
        if progress is not None:
            progress(len(done), n)
        if remaining:
            size = batch or self._chunk_size(len(remaining), executor.slots)
            local = executor.shares_disk
            tasks = [self._task(chunk, local) for chunk in _chunks(remaining, size)]
            for result in executor.map_unordered(run_chunk, tasks):
                records[result.runs[0]] = self._commit(result)
                report.simulated += len(result.runs)
                if progress is not None:
                    progress(len(done) + report.simulated, n)
        report.simulate_time = time.perf_counter() - start
        self._finalize(records, report, executor.label, start)
        report.wall_time = time.perf_counter() - start
        return report

    def _chunk_size(self, runs: int, slots: int) -> int:
        # four chunks a worker balance the load; the caps bound a chunk's memory
        per_run = math.floor(self.options.duration * self.options.output_rate + 1e-9) + 1
        by_memory = max(1, MAX_CHUNK_SAMPLES // per_run)
        return max(1, min(MAX_BATCH, by_memory, math.ceil(runs / (4 * slots))))

    def _check_workers(self, executor: Executor) -> None:
        """Remote workers must run the same cranesense and model as this machine."""
        mine = worker_identity(self.model)
        try:
            found = list(executor.map_unordered(worker_identity, [self.model] * executor.slots))
        except ExecutionError as exc:
            raise DatasetError(
                f"{executor.label}: the workers cannot run cranesense ({exc})"
            ) from None
        for theirs in found:
            if theirs != mine:
                key = next(k for k in mine if mine[k] != theirs.get(k))
                raise DatasetError(
                    f"{executor.label}: a worker has {key} = {theirs.get(key)!r}, this machine "
                    f"{mine[key]!r}; install the same cranesense on the workers"
                )

    def _task(self, runs: list[int], local: bool) -> ChunkTask:
        return ChunkTask(
            runs=tuple(runs),
            points=tuple(self.design.point(r) for r in runs),
            crane=self.crane,
            model=self.model,
            options=self.options,
            design=self.design.name,
            # absolute: a worker process need not share this one's working directory
            folder=str(self.out.resolve()) if local else None,
        )

    def _commit(self, result: ChunkResult) -> dict[str, Any]:
        # a remote worker sends its files back; a local one has written them already
        saved = result.save(self.out)
        record = {
            "runs": list(saved.runs),
            "failed": {str(k): v for k, v in saved.failed.items()},
            "nominal": {str(k): v for k, v in saved.nominal.items()},
            "samples": saved.samples,
            "data": saved.data_file,
        }
        # the record is the commit: written after the data it points to
        write_json(self.out / PARTS / f"{part_stem(saved.runs)}.json", record, durable=False)
        return record

    def _finalize(
        self, records: dict[int, dict[str, Any]], report: DatasetReport, label: str, start: float
    ) -> None:
        n = len(self.design)
        ordered = [records[k] for k in sorted(records)]
        covered = sorted(r for rec in ordered for r in rec["runs"])
        if covered != list(range(n)):
            raise DatasetError(f"{self.out}: the committed chunks do not cover the design")
        failed = {int(k): v for rec in ordered for k, v in rec["failed"].items()}
        nominal = {int(k): v for rec in ordered for k, v in rec["nominal"].items()}
        columns = _write_timeseries(
            self.out / TIMESERIES,
            [self.out / PARTS / rec["data"] for rec in ordered if rec["data"] is not None],
        )
        report.samples = sum(int(rec["samples"]) for rec in ordered)
        report.failed = failed
        _write_design(self.out / DESIGN_FILE, self.design, nominal, failed)
        report.wall_time = time.perf_counter() - start
        manifest = self._manifest(columns, report, failed, label)
        write_json(self.out / MANIFEST, manifest)
        shutil.rmtree(self.out / WORK, ignore_errors=True)

    def _manifest(
        self, columns: list[str], report: DatasetReport, failed: dict[int, str], label: str
    ) -> dict[str, Any]:
        design = self.design
        return {
            "format": FORMAT,
            "complete": True,
            "design": design.to_json(),
            "runs": len(design),
            "failed": [
                {"run": r, "reason": failed[r], "point": design.point(r)} for r in sorted(failed)
            ],
            "seed": design.seed,
            "model": self.model,
            "crane": self.crane.name,
            "spec_hash": self.crane.spec_hash(),
            "crane_spec": self.crane.values(),
            "output_rate": self.options.output_rate,
            "duration": self.options.duration,
            "scenario": self.options.to_json(),
            "factors": {f.name: {"unit": f.unit, "description": f.description} for f in FACTORS}
            | {SEED: {"unit": "1", "description": "turbulence seed, drawn per run"}},
            "samples": report.samples,
            "columns": columns,
            "input_channels": list(INPUT_CHANNELS),
            "output_channels": [*OUTPUT_CHANNELS, *(c for c in GANTRY_CHANNELS if c in columns)],
            "versions": versions(self.model),
            "identity": self.identity,
            "fingerprint": self.fingerprint,
            "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "generation": {
                "executor": label,
                "runs_simulated": report.simulated,
                "simulate_s": round(report.simulate_time, 3),
                "wall_time_s": round(report.wall_time, 3),
            },
        }


def generate_dataset(
    out: str | os.PathLike[str],
    design: Design,
    crane: CraneSpec,
    model: str = "reduced",
    options: RunOptions | None = None,
    executor: Executor | None = None,
    batch: int | None = None,
    progress: ProgressFn | None = None,
) -> DatasetReport:
    """Write (or resume, or find complete) the dataset of ``design`` in ``out``.

    See :class:`DatasetWriter`; ``executor`` must already be entered.
    """
    writer = DatasetWriter(out, design, crane, model, options)
    return writer.run(executor, batch, progress)


def versions(model: str) -> dict[str, str]:
    """Versions of the packages a dataset's numbers depend on."""
    names = ["numpy", "scipy", "numba", "pyarrow", "pydantic"]
    if model == "prototype":
        names.append("mujoco")
    out = {"cranesense": cranesense.__version__}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


# ---------------------------------------------------------------------- reading


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of a complete dataset; :class:`DatasetError` if there is none."""
    path = Path(folder)
    if not path.is_dir():
        what = "a file, not a dataset folder" if path.exists() else "no such dataset folder"
        raise DatasetError(f"{path}: {what}")
    manifest = path / MANIFEST
    if not manifest.exists():
        hint = " (unfinished: rerun its doe command)" if (path / WORK).exists() else ""
        raise DatasetError(f"{path}: no {MANIFEST}, not a complete dataset{hint}")
    data = _read_json(manifest, f"{manifest}: not a readable dataset manifest")
    if data.get("complete") is not True:
        raise DatasetError(f"{manifest}: the dataset is not complete")
    if data.get("format") != FORMAT:
        raise DatasetError(f"{manifest}: dataset format {data.get('format')!r} is not {FORMAT}")
    return data


# ---------------------------------------------------------------------- helpers


def _chunks(runs: list[int], size: int) -> Iterator[list[int]]:
    """Runs in pieces of at most ``size``, never spanning a gap: every chunk is a contiguous
    range of run numbers, so the parts consolidate in run order by their first run."""
    block: list[int] = []
    for r in runs:
        if block and (r != block[-1] + 1 or len(block) == size):
            yield block
            block = []
        block.append(r)
    if block:
        yield block


def _committed(parts: Path) -> dict[int, dict[str, Any]]:
    """Committed chunk records by first run; a record whose data went missing does not count."""
    for stray in parts.glob(".*.tmp"):
        stray.unlink(missing_ok=True)
    records: dict[int, dict[str, Any]] = {}
    seen: set[int] = set()
    for path in sorted(parts.glob("part-*.json")):
        try:
            rec = json.loads(path.read_text())
            runs = [int(r) for r in rec["runs"]]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if rec.get("data") is not None and _rows(parts / rec["data"]) != rec.get("samples"):
            continue
        if not runs or seen.intersection(runs):
            continue
        seen.update(runs)
        records[runs[0]] = rec
    return records


def _rows(part: Path) -> int | None:
    """Rows of an Arrow part file, None if it is missing or unreadable."""
    try:
        with pa.memory_map(str(part)) as source:
            reader = pa.ipc.open_file(source)
            return sum(reader.get_batch(i).num_rows for i in range(reader.num_record_batches))
    except (OSError, pa.ArrowException):
        return None


def _write_timeseries(target: Path, parts: list[Path]) -> list[str]:
    """Consolidate Arrow parts (in run order) into one Parquet file; returns its columns."""
    schema: pa.Schema | None = None
    pending: list[pa.Table] = []
    rows = 0
    with atomic(target) as tmp:
        writer: pq.ParquetWriter | None = None
        try:
            for part in parts:
                with pa.memory_map(str(part)) as source:
                    table = pa.ipc.open_file(source).read_all()
                if schema is None:
                    schema = table.schema
                    writer = _parquet_writer(tmp, schema)
                elif not table.schema.equals(schema):
                    raise DatasetError(f"{part}: its columns differ from the other parts'")
                pending.append(table)
                rows += table.num_rows
                if rows >= ROW_GROUP:
                    # row groups fall at fixed sample counts, whatever the chunking was
                    merged = pa.concat_tables(pending)
                    cut = (rows // ROW_GROUP) * ROW_GROUP
                    writer.write_table(merged.slice(0, cut), row_group_size=ROW_GROUP)
                    pending, rows = [merged.slice(cut)], rows - cut
            if schema is None:
                schema = _empty_schema()
                writer = _parquet_writer(tmp, schema)
            assert writer is not None
            if rows:
                writer.write_table(pa.concat_tables(pending), row_group_size=ROW_GROUP)
        finally:
            if writer is not None:
                writer.close()
    return list(schema.names)


def _parquet_writer(path: str, schema: pa.Schema) -> pq.ParquetWriter:
    dictionary = [c for c in DICTIONARY_COLUMNS if c in schema.names]
    return pq.ParquetWriter(path, schema, compression="snappy", use_dictionary=dictionary)


def _empty_schema() -> pa.Schema:
    names = ["time", *INPUT_CHANNELS, *OUTPUT_CHANNELS]
    return pa.schema([(RUN, pa.int64())] + [(c, pa.float64()) for c in dict.fromkeys(names)])


def _write_design(
    target: Path, design: Design, nominal: dict[int, dict[str, float]], failed: dict[int, str]
) -> None:
    n = len(design)
    columns: dict[str, Any] = {RUN: np.arange(n, dtype=np.int64)}
    for c in DESIGN_COLUMNS:
        columns[c] = design.points[c].astype(np.int64 if c == SEED else np.float64)
    for w in WHEELS:
        columns[f"nominal_wheel_load_{w}"] = np.array(
            [nominal.get(r, {}).get(w, math.nan) for r in range(n)], dtype=np.float64
        )
    columns["status"] = pa.array(
        [f"failed: {failed[r]}" if r in failed else STATUS_OK for r in range(n)], pa.string()
    )
    with atomic(target) as tmp:
        pq.write_table(pa.table(columns), tmp)


def _read_json(path: Path, message: str) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        raise DatasetError(message) from None
    if not isinstance(data, dict):
        raise DatasetError(message)
    return data


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out |= _flatten(v, f"{prefix}{k}.")
        return out
    return {prefix[:-1]: data}


def _short(value: Any) -> str:
    text = json.dumps(value) if value is not None else "nothing"
    return text if len(text) <= 40 else text[:16] + "..." + text[-8:]
