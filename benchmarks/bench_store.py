"""CPU cost of the service's store writes: rows per second and CPU per row, with the indexes
the replay queries use and without them.

The service at 50 cranes and 100 Hz (a 50 Hz model) writes 5,000 samples and 2,500 verdicts a
second; the writer commits every 50 ms, so each batch here is 250 samples and 125 verdicts of
the service's columns, spread over 50 cranes.

Run: ``python benchmarks/bench_store.py [--batches 200]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from common import cpu_name
from cranesense.store.database import SampleRow, SQLiteStore, VerdictRow
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS


def cost(
    folder: Path, batches: int, indexes: bool, tables: tuple[str, ...] = ("samples", "verdicts")
) -> tuple[float, float]:
    """(CPU per row [s], rows per second of wall time) for ``batches`` commits of the rows of
    ``tables``."""
    store = SQLiteStore(folder / "s.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS))
    try:
        store.flush()
        if not indexes:
            store._db.execute("DROP INDEX samples_source_time")
            store._db.execute("DROP INDEX verdicts_source_time")
        values = {c.name: 1.5 + c.id for c in proto.CHANNELS}
        verdict = {c: 2.5 for c in VERDICT_COLUMNS}
        cpu = 0.0
        wall = time.perf_counter()
        for b in range(batches):
            t = 1.7e9 + 0.05 * b
            batch = {
                "samples": [
                    SampleRow(i % 50, b * 250 + i, t + 2e-4 * i, t, values) for i in range(250)
                ],
                "verdicts": [VerdictRow(i % 50, t, "SAFE", (), 1, verdict) for i in range(125)],
                "events": [],
            }
            batch = {k: v if k in tables else [] for k, v in batch.items()}
            c0 = time.process_time()
            store._commit(batch)
            cpu += time.process_time() - c0
        wall = time.perf_counter() - wall
    finally:
        store.close()
    rows = batches * (250 * ("samples" in tables) + 125 * ("verdicts" in tables))
    return cpu / rows, rows / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=200)
    args = ap.parse_args()
    print(f"{cpu_name()}; {args.batches} commits of 375 rows")
    for indexes in (True, False):
        with tempfile.TemporaryDirectory() as tmp:
            per_row, rate = cost(Path(tmp), args.batches, indexes)
        print(
            f"{'with' if indexes else 'without'} the indexes: {1e6 * per_row:.1f} us CPU per row, "
            f"{rate:,.0f} rows/s ({7500 * per_row:.0%} of a core at the 50-crane rate)"
        )
    for table, per_second in (("samples", 5000), ("verdicts", 2500)):
        with tempfile.TemporaryDirectory() as tmp:
            per_row, rate = cost(Path(tmp), args.batches, True, (table,))
        print(
            f"{table} alone, with the indexes: {1e6 * per_row:.1f} us CPU per row "
            f"({per_second * per_row:.0%} of a core at the 50-crane rate)"
        )


if __name__ == "__main__":
    main()
