"""The embedded database: SQLite in WAL mode, written in batches off the hot path.

Three tables: ``samples`` (accepted sensor samples), ``verdicts`` and ``events`` (rejections
summarised, stale data, drift, retraining, model swaps). The value columns are named by the
caller, so this module knows nothing about cranes; times are seconds since the Unix epoch.

Writes are queued and committed by one writer thread every ``commit_interval`` seconds (or
``batch_size`` rows). A row counts as committed (:attr:`SQLiteStore.committed`) only after its
transaction has committed, and with ``synchronous=FULL`` a committed transaction survives a
crash of the process or the machine. What a crash can lose is therefore bounded by what was
queued but not yet committed: at most ``commit_interval`` seconds of data, never a row the
store has reported as committed.
"""

from __future__ import annotations

import itertools
import json
import operator
import queue
import re
import socket
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from cranesense.store.schema import SCHEMA_VERSION, migrations

__all__ = ["SCHEMA_VERSION", "EventRow", "SQLiteStore", "SampleRow", "StoreError", "VerdictRow"]

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_STATION = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


def default_station() -> str:
    """The station name when none is given: this machine's host name."""
    return socket.gethostname().split(".")[0] or "station"


def check_station(name: str) -> str:
    """``name`` if it is a valid station name (letters, digits, ``.``, ``_``, ``-``; 64 at most)."""
    if not _STATION.match(name):
        raise ValueError(
            f"invalid station name {name!r} (letters, digits, '.', '_', '-'; at most 64)"
        )
    return name


def latest_per_source(rows: Sequence[VerdictRow]) -> list[VerdictRow]:
    """The newest verdict of every source in ``rows`` (for ``crane_state``)."""
    latest: dict[int, VerdictRow] = {}
    for r in rows:
        held = latest.get(r.source)
        if held is None or r.time >= held.time:
            latest[r.source] = r
    return list(latest.values())


class StoreError(RuntimeError):
    """The database cannot be opened or written; the message names the file."""


# rows are named tuples: the service makes thousands a second, at a third of a frozen
# dataclass's cost; the empty defaults are shared and never written to
class SampleRow(NamedTuple):
    source: int
    sequence: int
    sensor_time: float
    received_time: float
    values: Mapping[str, float]


class VerdictRow(NamedTuple):
    source: int
    time: float
    verdict: str
    criteria: Sequence[str] = ()
    model_version: int = 0
    values: Mapping[str, float] = {}
    reasons: Sequence[str] = ()


class EventRow(NamedTuple):
    time: float
    source: int | None
    kind: str
    detail: Mapping[str, Any] = {}


MAX_PARAMETERS = 999
"""Bound parameters per statement (SQLite's lowest compiled-in limit)."""


def _insert(
    db: sqlite3.Connection,
    table: str,
    names: Sequence[str],
    rows: Sequence[Any],
    values: Callable[[Any], tuple],
) -> None:
    """Insert ``rows`` (as ``values`` lays them out) many per statement.

    Python's sqlite3 takes the interpreter lock back for every statement it steps; one
    statement per row would make the writer thread contend for it thousands of times a
    second with the service's event loop. Each statement's parameters are laid out just
    before it runs, so the lock is never held for a whole batch.
    """
    width = len(names)
    per = max(1, MAX_PARAMETERS // width)
    one = "(" + ", ".join("?" * width) + ")"
    quoted = ", ".join(f'"{n}"' for n in names)
    head = f"INSERT INTO {table} ({quoted}) VALUES "
    n_full = len(rows) // per
    if n_full:
        db.executemany(
            head + ", ".join([one] * per),
            (
                tuple(itertools.chain.from_iterable(map(values, rows[i : i + per])))
                for i in range(0, n_full * per, per)
            ),
        )
    rest = rows[n_full * per :]
    if rest:
        db.execute(
            head + ", ".join([one] * len(rest)),
            tuple(itertools.chain.from_iterable(map(values, rest))),
        )


_SOURCE = operator.attrgetter("source")


def _by_source(rows: list[Any]) -> list[Any]:
    """``rows`` grouped by crane, each crane's in their order of arrival.

    A batch holds every crane's rows interleaved; inserted in that order, each row of the
    ``(source, time)`` indexes lands on another crane's leaf page. Grouped, a crane's rows
    follow each other onto one page: SQLite's share of a commit falls by about a fifth.
    """
    return sorted(rows, key=_SOURCE)  # stable: a crane's rows keep their order


class SQLiteStore:
    """Samples, verdicts and events in one SQLite file (WAL).

    Parameters
    ----------
    path
        Database file; created with the current schema if missing, migrated if older.
    sample_columns, verdict_columns
        Names of the value columns. Columns missing from an existing file are added.
    commit_interval
        Longest time a queued row waits for its commit [s].
    batch_size
        Rows that trigger a commit before the interval is up.
    station
        Written into every row's ``station`` column (default: the host name).
    """

    def __init__(
        self,
        path: str | Path,
        sample_columns: Sequence[str] = (),
        verdict_columns: Sequence[str] = (),
        commit_interval: float = 0.05,
        batch_size: int = 2000,
        station: str | None = None,
    ) -> None:
        for name in (*sample_columns, *verdict_columns):
            if not _NAME.match(name):
                raise ValueError(f"invalid column name {name!r}")
        self.station = check_station(station if station is not None else default_station())
        self.path = Path(path)
        self.sample_columns = tuple(sample_columns)
        self.verdict_columns = tuple(verdict_columns)
        self.commit_interval = commit_interval
        self.batch_size = batch_size
        self._queue: queue.Queue[Any] = queue.Queue()
        self._lock = threading.Lock()
        self._committed = {"samples": 0, "verdicts": 0, "events": 0}
        self._error: BaseException | None = None
        self._db = self._open(self.path)
        self._closed = False
        self._writer = threading.Thread(target=self._run, name="store-writer", daemon=True)
        self._writer.start()

    # -- opening and migrating ------------------------------------------------------------

    def _open(self, path: Path) -> sqlite3.Connection:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
            version = db.execute("PRAGMA user_version").fetchone()[0]
            steps = migrations("sqlite", self.sample_columns, self.verdict_columns)
            if version > len(steps):
                raise StoreError(
                    f"{path}: schema version {version} is newer than this cranesense ({len(steps)})"
                )
            for v in range(version, len(steps)):
                db.execute("BEGIN")
                for sql in steps[v]:
                    db.execute(sql)
                db.execute(f"PRAGMA user_version = {v + 1}")
                db.execute("COMMIT")
            self._add_missing_columns(db, "samples", self.sample_columns)
            self._add_missing_columns(db, "verdicts", self.verdict_columns)
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{path}: not a usable cranesense database ({exc})") from None
        return db

    @staticmethod
    def _add_missing_columns(db: sqlite3.Connection, table: str, columns: Sequence[str]) -> None:
        have = {row[1] for row in db.execute(f"PRAGMA table_info({table})")}
        for name in columns:
            if name not in have:
                db.execute(f'ALTER TABLE {table} ADD COLUMN "{name}" REAL')

    # -- writing --------------------------------------------------------------------------

    def add_samples(self, rows: Iterable[SampleRow]) -> None:
        """Queue accepted samples for the next commit."""
        self._put(("samples", list(rows)))

    def add_verdicts(self, rows: Iterable[VerdictRow]) -> None:
        self._put(("verdicts", list(rows)))

    def add_event(self, row: EventRow) -> None:
        self._put(("events", [row]))

    def _put(self, item: tuple[str, list[Any]]) -> None:
        if self._error is not None:
            raise StoreError(f"{self.path}: the writer failed: {self._error}")
        if self._closed:
            raise StoreError(f"{self.path}: the store is closed")
        self._queue.put(item)

    @property
    def committed(self) -> dict[str, int]:
        """Rows committed to disk so far in this session, per table."""
        with self._lock:
            return dict(self._committed)

    @property
    def pending(self) -> int:
        """Batches queued and not yet committed."""
        return self._queue.qsize()

    def flush(self, timeout: float = 10.0) -> None:
        """Block until everything queued before this call is committed."""
        done = threading.Event()
        self._put(("flush", [done]))
        if not done.wait(timeout):
            raise StoreError(f"{self.path}: flush did not finish in {timeout} s")
        if self._error is not None:
            raise StoreError(f"{self.path}: the writer failed: {self._error}")

    def close(self) -> None:
        """Commit what is queued and close the file."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        self._queue.put(None)
        self._writer.join()
        self._db.close()

    def __enter__(self) -> SQLiteStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        stop = False
        while not stop:
            batch: dict[str, list[Any]] = {"samples": [], "verdicts": [], "events": []}
            flushes: list[threading.Event] = []
            deadline = time.monotonic() + self.commit_interval
            n = 0
            while n < self.batch_size:
                try:
                    item = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
                except queue.Empty:
                    break
                if item is None:
                    stop = True
                    break
                kind, rows = item
                if kind == "flush":
                    flushes += rows
                    break
                batch[kind] += rows
                n += len(rows)
            if n:
                try:
                    self._commit(batch)
                except BaseException as exc:  # keep the error for the producers
                    self._error = exc
            for event in flushes:
                event.set()

    def _commit(self, batch: dict[str, list[Any]]) -> None:
        db = self._db
        station = self.station
        db.execute("BEGIN")
        try:
            if batch["samples"]:
                cols = self.sample_columns
                _insert(
                    db,
                    "samples",
                    ["station", "source", "sequence", "sensor_time", "received_time", *cols],
                    _by_source(batch["samples"]),
                    lambda r: (
                        station,
                        r.source,
                        r.sequence,
                        r.sensor_time,
                        r.received_time,
                        *map(r.values.get, cols),
                    ),
                )
            if batch["verdicts"]:
                cols = self.verdict_columns
                _insert(
                    db,
                    "verdicts",
                    [
                        "station",
                        "source",
                        "time",
                        "verdict",
                        "criteria",
                        "model_version",
                        "reasons",
                        *cols,
                    ],
                    _by_source(batch["verdicts"]),
                    lambda r: (
                        station,
                        r.source,
                        r.time,
                        r.verdict,
                        ",".join(r.criteria),
                        r.model_version,
                        json.dumps(list(r.reasons)) if r.reasons else "[]",
                        *map(r.values.get, cols),
                    ),
                )
                db.executemany(
                    "INSERT INTO crane_state (station, source, time, verdict, criteria, reasons, "
                    "model_version) VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (station, source) "
                    "DO UPDATE SET time = excluded.time, verdict = excluded.verdict, "
                    "criteria = excluded.criteria, reasons = excluded.reasons, "
                    "model_version = excluded.model_version "
                    "WHERE excluded.time >= crane_state.time",
                    [
                        (
                            station,
                            r.source,
                            r.time,
                            r.verdict,
                            ",".join(r.criteria),
                            json.dumps(list(r.reasons)),
                            r.model_version,
                        )
                        for r in latest_per_source(batch["verdicts"])
                    ],
                )
            if batch["events"]:
                db.executemany(
                    "INSERT INTO events (station, time, source, kind, detail) "
                    "VALUES (?, ?, ?, ?, ?)",
                    [
                        (station, r.time, r.source, r.kind, json.dumps(r.detail))
                        for r in batch["events"]
                    ],
                )
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise
        with self._lock:
            for kind in self._committed:
                self._committed[kind] += len(batch[kind])

    # -- reading --------------------------------------------------------------------------

    def _reader(self) -> sqlite3.Connection:
        reader = sqlite3.connect(self.path)
        reader.row_factory = sqlite3.Row
        return reader

    def count(self, table: str, source: int | None = None, station: str | None = None) -> int:
        """Rows on disk in ``samples``, ``verdicts`` or ``events`` (all sessions)."""
        if table not in self._committed:
            raise ValueError(f"no table {table!r}")
        where, args = _where(source=source, station=station)
        reader = sqlite3.connect(self.path)
        try:
            return reader.execute(f"SELECT COUNT(*) FROM {table}{where}", args).fetchone()[0]
        finally:
            reader.close()

    def samples(
        self,
        source: int,
        start: float = float("-inf"),
        end: float = float("inf"),
        station: str | None = None,
    ) -> list[dict[str, Any]]:
        """Samples of one source between two sensor times, oldest first (any station if None)."""
        return self._select("samples", "sensor_time", source, start, end, station)

    def verdicts(
        self,
        source: int,
        start: float = float("-inf"),
        end: float = float("inf"),
        station: str | None = None,
    ) -> list[dict[str, Any]]:
        return self._select("verdicts", "time", source, start, end, station)

    def events(self, kind: str | None = None, station: str | None = None) -> list[dict[str, Any]]:
        where, args = _where(kind=kind, station=station)
        reader = self._reader()
        try:
            rows = reader.execute(f"SELECT * FROM events{where} ORDER BY time", args).fetchall()
        finally:
            reader.close()
        return [dict(r) | {"detail": json.loads(r["detail"])} for r in rows]

    def fleet(self) -> list[dict[str, Any]]:
        """Every station's cranes with their latest stored verdict."""
        reader = self._reader()
        try:
            rows = reader.execute("SELECT * FROM crane_state ORDER BY station, source").fetchall()
        finally:
            reader.close()
        return [dict(r) | {"reasons": json.loads(r["reasons"])} for r in rows]

    def prune(self, before: float) -> dict[str, int]:
        """Delete rows older than ``before`` (Unix time [s]); the rows deleted per table."""
        self.flush()
        gone = {}
        db = self._reader()
        try:
            for table, column in (("samples", "sensor_time"), ("verdicts", "time")):
                gone[table] = db.execute(
                    f"DELETE FROM {table} WHERE {column} < ?", (before,)
                ).rowcount
            gone["events"] = db.execute("DELETE FROM events WHERE time < ?", (before,)).rowcount
            db.commit()
        finally:
            db.close()
        return gone

    def _select(
        self, table: str, column: str, source: int, start: float, end: float, station: str | None
    ) -> list[dict[str, Any]]:
        where, args = _where(source=source, station=station)
        reader = self._reader()
        try:
            rows = reader.execute(
                f"SELECT * FROM {table}{where} AND {column} BETWEEN ? AND ? ORDER BY {column}",
                (*args, max(start, -1e300), min(end, 1e300)),
            ).fetchall()
        finally:
            reader.close()
        return [dict(r) for r in rows]


def _where(**equal: object) -> tuple[str, tuple]:
    """A ``WHERE`` clause for the given column values (None: any value)."""
    pairs = [(k, v) for k, v in equal.items() if v is not None]
    if not pairs:
        return " WHERE 1", ()
    return " WHERE " + " AND ".join(f"{k} = ?" for k, _ in pairs), tuple(v for _, v in pairs)
