"""Reading a training dataset folder (docs/dataset.md) and splitting it by run.

A dataset is ``manifest.json``, ``design.parquet`` and ``timeseries.parquet``. A split never
cuts a run: it puts every time step of a run on one side. :func:`before_impact` may end runs
early, at a carriage's first end-buffer contact.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cranesense.spec import WHEELS

FORMAT = 1
"""The dataset format this reader understands (``manifest.json`` ``format``)."""
NOMINAL_COLUMNS: tuple[str, ...] = tuple(f"nominal_wheel_load_{w}" for w in WHEELS)
IMPACT_CHANNELS: tuple[str, ...] = ("buffer_force_trolley", "buffer_force_gantry")
"""End-buffer forces: a run's impact starts at the first sample where either is not zero."""


class DatasetError(ValueError):
    """A dataset folder that is missing, incomplete or not in the documented format."""


@dataclass(frozen=True)
class Dataset:
    """The runs of one dataset, as per-run arrays of the requested channels.

    Attributes
    ----------
    path
        The dataset folder.
    manifest
        ``manifest.json`` as read.
    fingerprint
        The manifest's ``fingerprint`` (else the SHA-256 of ``manifest.json``): tells whether a
        model was trained on this dataset.
    runs
        Run numbers that have samples, ascending.
    channels
        Names of the columns in :attr:`data`.
    data
        One ``(n_samples, len(channels))`` float64 array per run, in :attr:`runs` order.
    time
        One time vector [s] per run.
    nominal
        ``(len(runs), 4)`` nominal wheel loads FL, FR, RL, RR [N].
    """

    path: Path
    manifest: dict[str, Any]
    fingerprint: str
    runs: np.ndarray
    channels: tuple[str, ...]
    data: tuple[np.ndarray, ...]
    time: tuple[np.ndarray, ...]
    nominal: np.ndarray

    @property
    def spec_hash(self) -> str:
        """The crane spec hash the runs were simulated with."""
        return str(self.manifest.get("spec_hash", ""))

    @property
    def sample_rate(self) -> float:
        """Samples per second (from the time column of the first run)."""
        t = self.time[0]
        return float(1.0 / np.median(np.diff(t))) if t.size > 1 else float("nan")

    def arrays(self, names: tuple[str, ...] | list[str], runs: np.ndarray | None = None):
        """Per-run arrays of the channels ``names`` for the run numbers ``runs`` (all: None)."""
        cols = [self.channels.index(n) for n in names]
        return [self.data[i][:, cols] for i in self.index(runs)]

    def index(self, runs: np.ndarray | None = None) -> np.ndarray:
        """Positions of run numbers in :attr:`runs`."""
        if runs is None:
            return np.arange(self.runs.size)
        pos = np.searchsorted(self.runs, runs)
        bad = (pos >= self.runs.size) | (self.runs[np.minimum(pos, self.runs.size - 1)] != runs)
        if np.any(bad):
            raise DatasetError(f"{self.path}: no run {int(np.asarray(runs)[bad][0])} in dataset")
        return pos

    def safety_value(self, key: str, default: float) -> float:
        """A value of the crane's ``safety`` group from the manifest, or ``default``."""
        try:
            return float(self.manifest["crane_spec"]["safety"][key])
        except (KeyError, TypeError, ValueError):
            return default


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_bytes())
    except FileNotFoundError:
        raise DatasetError(f"{path.parent}: not a dataset (no manifest.json)") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: manifest is not a JSON object")
    return data


def _schema(path: Path) -> pa.Schema:
    if not path.is_file():
        raise DatasetError(f"{path.parent}: missing {path.name}")
    try:
        return pq.read_schema(path)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: not a readable Parquet file ({exc})") from None


def _read_table(path: Path, columns: list[str] | None) -> pa.Table:
    schema = _schema(path)
    if columns is not None:
        missing = [c for c in columns if c not in schema.names]
        if missing:
            raise DatasetError(f"{path}: missing column(s) {', '.join(missing)}")
    try:
        return pq.read_table(path, columns=columns)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from None


def read_dataset(
    path: str | Path,
    channels: tuple[str, ...] | list[str],
    allow_incomplete: bool = False,
    optional: tuple[str, ...] | list[str] = (),
) -> Dataset:
    """Read the runs of a dataset folder, keeping only ``channels`` of the time series.

    Parameters
    ----------
    path
        The dataset folder.
    channels
        Time-series columns to load (besides ``run`` and ``time``).
    allow_incomplete
        Accept a manifest with ``"complete": false`` (a design still running).
    optional
        Columns loaded too where the dataset has them (the portal's corner loads, which a
        dataset of a crane without a portal, or an older one, lacks).

    Raises
    ------
    DatasetError
        With a one-line reason: missing files or columns, an incomplete or unknown-format
        dataset, unsorted samples, runs without a design row.
    """
    folder = Path(path)
    if not folder.is_dir():
        what = "a file, not a dataset folder" if folder.exists() else "no such dataset folder"
        raise DatasetError(f"{folder}: {what}")
    mpath = folder / "manifest.json"
    manifest = _read_json(mpath)
    if manifest.get("format") != FORMAT:
        raise DatasetError(f"{mpath}: format {manifest.get('format')!r}, expected {FORMAT}")
    if manifest.get("complete") is not True and not allow_incomplete:
        raise DatasetError(f"{folder}: dataset is incomplete (manifest complete is not true)")
    if not manifest.get("spec_hash"):
        raise DatasetError(f"{mpath}: no spec_hash")
    # the design's own fingerprint names its content; a hand-made dataset has its file hash
    fingerprint = str(manifest.get("fingerprint") or hashlib.sha256(mpath.read_bytes()).hexdigest())

    if optional:
        present = set(_schema(folder / "timeseries.parquet").names)
        channels = (*channels, *(c for c in optional if c in present))
    channels = tuple(dict.fromkeys(channels))
    ts = _read_table(folder / "timeseries.parquet", ["run", "time", *channels])
    run_col = ts.column("run").to_numpy().astype(np.int64)
    time_col = ts.column("time").to_numpy().astype(np.float64)
    if run_col.size == 0:
        raise DatasetError(f"{folder}: timeseries.parquet has no samples")
    values = np.column_stack([ts.column(c).to_numpy().astype(np.float64) for c in channels])
    if np.any(np.diff(run_col) < 0):
        raise DatasetError(f"{folder}: timeseries.parquet is not sorted by run")
    runs, starts = np.unique(run_col, return_index=True)
    ends = np.append(starts[1:], run_col.size)
    data, times = [], []
    for r, a, b in zip(runs, starts, ends, strict=True):
        t = time_col[a:b]
        if t.size > 1 and np.any(np.diff(t) <= 0):
            raise DatasetError(f"{folder}: run {r} is not sorted by time")
        block = values[a:b]
        if not np.all(np.isfinite(block)):
            raise DatasetError(f"{folder}: run {r} has non-finite values")
        data.append(block)
        times.append(t)

    design = _read_table(folder / "design.parquet", ["run", *NOMINAL_COLUMNS])
    d_runs = design.column("run").to_numpy().astype(np.int64)
    d_nom = np.column_stack([design.column(c).to_numpy() for c in NOMINAL_COLUMNS])
    order = np.argsort(d_runs)
    d_runs, d_nom = d_runs[order], d_nom[order]
    pos = np.searchsorted(d_runs, runs)
    ok = (pos < d_runs.size) & (d_runs[np.minimum(pos, d_runs.size - 1)] == runs)
    if not np.all(ok):
        raise DatasetError(f"{folder}: run {runs[~ok][0]} has samples but no design row")
    return Dataset(
        path=folder,
        manifest=manifest,
        fingerprint=fingerprint,
        runs=runs,
        channels=channels,
        data=tuple(data),
        time=tuple(times),
        nominal=d_nom[pos].astype(np.float64),
    )


def before_impact(dataset: Dataset, min_samples: int = 2) -> Dataset:
    """The dataset with each run ending before its first end-buffer contact.

    A run whose carriage reaches a buffer within ``min_samples`` samples is left out. Raises
    :class:`DatasetError` if the dataset was read without :data:`IMPACT_CHANNELS` (a dataset
    from before the buffers has no impacts: its runs come back whole).
    """
    cols = [c for c in IMPACT_CHANNELS if c in dataset.channels]
    if not cols:
        if set(IMPACT_CHANNELS) & set(dataset.manifest.get("columns", ())):
            raise DatasetError(
                f"{dataset.path}: read without {', '.join(IMPACT_CHANNELS)}; cannot find impacts"
            )
        return dataset
    idx = [dataset.channels.index(c) for c in cols]
    keep, data, times = [], [], []
    for i, a in enumerate(dataset.data):
        hit = np.nonzero((a[:, idx] != 0.0).any(axis=1))[0]
        end = int(hit[0]) if hit.size else a.shape[0]
        if end >= min_samples:
            keep.append(i)
            data.append(a[:end])
            times.append(dataset.time[i][:end])
    return Dataset(
        path=dataset.path,
        manifest=dataset.manifest,
        fingerprint=dataset.fingerprint,
        runs=dataset.runs[keep],
        channels=dataset.channels,
        data=tuple(data),
        time=tuple(times),
        nominal=dataset.nominal[keep],
    )


@dataclass(frozen=True)
class Split:
    """Run numbers of the training, validation and test (held-out) sets; disjoint."""

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray

    def to_json(self) -> dict[str, list[int]]:
        return {k: [int(r) for r in getattr(self, k)] for k in ("train", "val", "test")}

    @classmethod
    def from_json(cls, data: dict[str, list[int]]) -> Split:
        return cls(*(np.asarray(data[k], dtype=np.int64) for k in ("train", "val", "test")))


def split_runs(
    runs: np.ndarray, test_fraction: float = 0.2, val_fraction: float = 0.1, seed: int = 0
) -> Split:
    """Split run numbers (never time steps): ``test_fraction`` held out, then
    ``val_fraction`` of the rest for validation; at least one run in each when possible."""
    runs = np.asarray(runs, dtype=np.int64)
    if runs.size < 3:
        raise DatasetError(
            f"need at least 3 runs to split (train, validation, test), got {runs.size}"
        )
    perm = np.random.default_rng(seed).permutation(runs)
    n_test = min(max(1, round(test_fraction * runs.size)), runs.size - 2)
    rest = perm[n_test:]
    n_val = min(max(1, round(val_fraction * rest.size)), rest.size - 1)
    return Split(np.sort(rest[n_val:]), np.sort(rest[:n_val]), np.sort(perm[:n_test]))
