"""``cranesense store copy``: a station's SQLite file into the fleet database (a backfill).

Rows keep their station (a file from before stations existed takes the one given); the fleet
database's natural keys make a second copy of the same file store nothing new.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from cranesense.store.database import EventRow, SampleRow, SQLiteStore, StoreError, VerdictRow
from cranesense.store.postgres import PostgresStore

_FIXED = {
    "samples": {"station", "source", "sequence", "sensor_time", "received_time"},
    "verdicts": {"station", "source", "time", "verdict", "criteria", "model_version", "reasons"},
}
CHUNK = 20_000


def _columns(db: sqlite3.Connection, table: str) -> list[str]:
    return [r[1] for r in db.execute(f"PRAGMA table_info({table})") if r[1] not in _FIXED[table]]


def _rows(db: sqlite3.Connection, sql: str, args: tuple) -> Iterator[list[sqlite3.Row]]:
    cursor = db.execute(sql, args)
    while chunk := cursor.fetchmany(CHUNK):
        yield chunk


def copy_sqlite(
    source: str | Path,
    url: str,
    station: str | None = None,
    password_file: str | Path | None = None,
) -> dict[str, dict[str, int]]:
    """Copy every row of ``source`` into ``url``; the rows sent per station and table.

    ``station`` names the rows stored without one (files written before version 3).
    """
    path = Path(source)
    if not path.is_file():
        raise StoreError(f"{path}: no such database")
    SQLiteStore(path, station=station).close()  # brings an older file to the current schema
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    db.row_factory = sqlite3.Row
    try:
        sample_cols, verdict_cols = _columns(db, "samples"), _columns(db, "verdicts")
        stations = {
            r[0]
            for t in ("samples", "verdicts", "events")
            for r in db.execute(f"SELECT DISTINCT station FROM {t}")
        }
        if "" in stations and station is None:
            raise StoreError(f"{path} has rows without a station: give --station NAME")
        sent: dict[str, dict[str, int]] = {}
        for name in sorted(stations):
            target = name or station
            assert target is not None
            with PostgresStore(
                url, sample_cols, verdict_cols, station=target, password_file=password_file
            ) as store:
                for chunk in _rows(
                    db, "SELECT * FROM samples WHERE station = ? ORDER BY rowid", (name,)
                ):
                    store.add_samples(
                        SampleRow(
                            r["source"],
                            r["sequence"],
                            r["sensor_time"],
                            r["received_time"],
                            {c: r[c] for c in sample_cols},
                        )
                        for r in chunk
                    )
                for chunk in _rows(
                    db, "SELECT * FROM verdicts WHERE station = ? ORDER BY rowid", (name,)
                ):
                    store.add_verdicts(_verdict(r, verdict_cols) for r in chunk)
                for chunk in _rows(
                    db, "SELECT * FROM events WHERE station = ? ORDER BY rowid", (name,)
                ):
                    for r in chunk:
                        store.add_event(
                            EventRow(r["time"], r["source"], r["kind"], json.loads(r["detail"]))
                        )
                store.flush(600.0)
                if any(store.dropped.values()):
                    lost = sum(store.dropped.values())
                    raise StoreError(
                        f"{store.path}: {lost} rows not copied (the database went away); copy again"
                    )
                sent[target] = store.committed
    finally:
        db.close()
    return sent


def _verdict(r: sqlite3.Row, cols: list[str]) -> VerdictRow:
    values: dict[str, Any] = {c: r[c] for c in cols}
    criteria = tuple(c for c in r["criteria"].split(",") if c)
    return VerdictRow(
        r["source"],
        r["time"],
        r["verdict"],
        criteria,
        r["model_version"],
        values,
        tuple(json.loads(r["reasons"])),
    )
