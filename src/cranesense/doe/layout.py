"""The dataset folder's file names (a contract, ``docs/dataset.md``) and atomic writes."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"
DESIGN_FILE = "design.parquet"
TIMESERIES = "timeseries.parquet"
SCENARIOS = "scenarios"
WORK = ".work"
"""Hidden folder of an unfinished dataset: its identity and the committed chunks."""
PARTS = f"{WORK}/parts"


def run_name(run: int) -> str:
    """The scenario name (and file stem) of a run: ``run-00042``."""
    return f"run-{run:05d}"


def part_stem(runs: Sequence[int]) -> str:
    """File stem of a chunk's part: ``part-00032-00047`` (first and last run)."""
    return f"part-{runs[0]:05d}-{runs[-1]:05d}"


@contextlib.contextmanager
def atomic(target: Path, durable: bool = True) -> Iterator[str]:
    """A temporary path beside ``target``, moved over it only if the block succeeds.

    ``durable=False`` skips the flush to disk: the file survives a killed process, not a
    power cut (a part file, which a resume checks and redoes if it is unreadable).
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        yield tmp
        if durable:
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_bytes(target: Path, data: bytes, durable: bool = True) -> None:
    """Write ``data`` to ``target`` atomically."""
    with atomic(target, durable) as tmp, open(tmp, "wb") as fh:
        fh.write(data)


def write_json(target: Path, data: dict[str, Any], durable: bool = True) -> None:
    """Write ``data`` as indented JSON to ``target`` atomically."""
    write_bytes(target, (json.dumps(data, indent=2) + "\n").encode(), durable)
