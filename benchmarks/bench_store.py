"""CPU cost of the service's store writes: per row on the service's side (laying the rows out
and pickling them for the writer's process) and on the writer's (unpickling, inserting,
committing), with the indexes the replay queries use and without them.

A fleet of plant cranes at 100 Hz (samples carrying the channels due at each tick of the
plant's sensors: :data:`cranesense.fusion.plant.SENSORS`) and a 50 Hz model (a verdict every
other tick); the writer commits every 50 ms, so each commit holds 5 ticks of every crane.

Run: ``python benchmarks/bench_store.py [--cranes 220] [--batches 200]``.
"""

from __future__ import annotations

import argparse
import pickle
import tempfile
import time
from pathlib import Path

from common import cpu_name
from cranesense.fusion.plant import PLANT_RATE, SENSORS
from cranesense.store.database import SampleRow, SQLiteStore, VerdictRow
from cranesense.store.process import encode_rows
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS

TICKS = 5
"""Ticks of 10 ms in one 50 ms commit."""


def _due(tick: int) -> dict[str, float]:
    """A plant crane's datagram values at ``tick`` (100 Hz): the sensors due then."""
    return {
        s.channel: 1.5 + k + tick
        for k, s in enumerate(SENSORS)
        if tick % round(PLANT_RATE / s.rate) == 0
    }


def cost(
    folder: Path,
    cranes: int,
    batches: int,
    indexes: bool = True,
    tables: tuple[str, ...] = ("samples", "verdicts"),
) -> tuple[float, float, int]:
    """(service's CPU per row, writer's CPU per row [s], rows) over ``batches`` commits."""
    store = SQLiteStore(folder / "s.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS))
    try:
        store.flush()
        if not indexes:
            store._db.execute("DROP INDEX samples_source_time")
            store._db.execute("DROP INDEX verdicts_source_time")
        verdict = {c: 2.5 for c in VERDICT_COLUMNS}
        service = writer = 0.0
        rows = 0
        for b in range(batches):
            t = 1.7e9 + 0.05 * b
            made = {"samples": [], "verdicts": []}
            for k in range(TICKS):
                tick = b * TICKS + k
                values = _due(tick)
                made["samples"] += [
                    SampleRow(c, tick, t + 0.01 * k, t + 0.01 * k + 1e-3, dict(values))
                    for c in range(cranes)
                ]
                if tick % 2 == 0:
                    made["verdicts"] += [
                        VerdictRow(c, t + 0.01 * k, "SAFE", (), 1, dict(verdict), ())
                        for c in range(cranes)
                    ]
            c0 = time.process_time()
            messages = [encode_rows(table, made[table]) for table in tables]
            c1 = time.process_time()
            batch = {"samples": [], "verdicts": [], "events": []}
            for m in messages:
                table, blocks = pickle.loads(m)
                batch[table] += blocks
            store._commit(batch)
            c2 = time.process_time()
            service += c1 - c0
            writer += c2 - c1
            rows += sum(len(made[table]) for table in tables)
    finally:
        store.close()
    return service / rows, writer / rows, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cranes", type=int, default=220)
    ap.add_argument("--batches", type=int, default=200, help="commits (50 ms of rows each)")
    args = ap.parse_args()
    seconds = 0.05 * args.batches
    print(f"{cpu_name()}; {args.batches} commits of {args.cranes} cranes' 50 ms")
    for indexes in (True, False):
        with tempfile.TemporaryDirectory() as tmp:
            service, writer, rows = cost(Path(tmp), args.cranes, args.batches, indexes)
        print(
            f"{'with' if indexes else 'without'} the indexes: service {1e6 * service:.2f} us "
            f"a row, writer {1e6 * writer:.2f} us a row ({writer * rows / seconds:.0%} of a core"
            f" at {args.cranes} cranes; the service's side {service * rows / seconds:.0%})"
        )
    for table in ("samples", "verdicts"):
        with tempfile.TemporaryDirectory() as tmp:
            service, writer, rows = cost(Path(tmp), args.cranes, args.batches, True, (table,))
        print(
            f"{table} alone, with the indexes: service {1e6 * service:.2f} us a row, writer "
            f"{1e6 * writer:.2f} us a row ({writer * rows / seconds:.0%} of a core)"
        )


if __name__ == "__main__":
    main()
