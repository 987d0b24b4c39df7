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
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from cranesense.store.rows import (
    BLOCKS,
    SAMPLE_FIELDS,
    VERDICT_FIELDS,
    Block,
    EventRow,
    SampleRow,
    VerdictRow,
    latest_per_source,
)
from cranesense.store.schema import SCHEMA_VERSION, migrations

__all__ = [
    "SCHEMA_VERSION",
    "EventRow",
    "SQLiteStore",
    "SampleRow",
    "StoreError",
    "VerdictRow",
    "latest_per_source",
]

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


class StoreError(RuntimeError):
    """The database cannot be opened or written; the message names the file."""


_BY_SOURCE = operator.itemgetter(0)
_BY_SOURCE_AND_TIME = operator.itemgetter(0, 1)
_FIELDS = {"samples": SAMPLE_FIELDS, "verdicts": VERDICT_FIELDS}
"""The fixed fields that open a block's row, per table."""


def _merged(blocks: Iterable[Block]) -> dict[tuple[str, ...], list[list[tuple]]]:
    """The row lists of ``blocks`` by their columns, in their order (not copied)."""
    out: dict[tuple[str, ...], list[list[tuple]]] = {}
    for columns, rows in blocks:
        out.setdefault(columns, []).append(rows)
    return out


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
        self._statements: dict[tuple[str, tuple[str, ...]], tuple[str, list[int] | None]] = {}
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
        self._put(("samples", BLOCKS["samples"](rows)))

    def add_verdicts(self, rows: Iterable[VerdictRow]) -> None:
        self._put(("verdicts", BLOCKS["verdicts"](rows)))

    def add_blocks(self, table: str, blocks: Iterable[Block]) -> None:
        """Queue rows of ``samples`` or ``verdicts`` already laid out in
        :class:`~cranesense.store.rows.Block`\\ s (the writer process takes them so)."""
        if table not in BLOCKS:
            raise ValueError(f"no blocks for table {table!r}")
        self._put((table, list(blocks)))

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
                n += sum(len(b.rows) for b in rows) if kind in BLOCKS else len(rows)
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
        counts = {"events": len(batch["events"])}
        latest: dict[int, tuple] = {}
        db.execute("BEGIN")
        try:
            counts["samples"] = self._insert_blocks("samples", batch["samples"], _BY_SOURCE)
            # by time within a crane too: a crane's last row is its newest verdict
            counts["verdicts"] = self._insert_blocks(
                "verdicts", batch["verdicts"], _BY_SOURCE_AND_TIME, latest
            )
            if latest:
                db.executemany(
                    "INSERT INTO crane_state (station, source, time, verdict, criteria, reasons, "
                    "model_version) VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (station, source) "
                    "DO UPDATE SET time = excluded.time, verdict = excluded.verdict, "
                    "criteria = excluded.criteria, reasons = excluded.reasons, "
                    "model_version = excluded.model_version "
                    "WHERE excluded.time >= crane_state.time",
                    [(station, s, t, v, c, r, m) for s, t, v, c, m, r in latest.values()],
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
                self._committed[kind] += counts[kind]

    def _insert_blocks(
        self,
        table: str,
        blocks: list[Block],
        order: Callable[[tuple], Any],
        latest: dict[int, tuple] | None = None,
    ) -> int:
        """Insert ``blocks`` of ``table``, each column set's rows grouped by crane; the rows
        inserted. ``latest`` takes every crane's last row (its fixed fields) in ``order``.

        A batch holds every crane's rows interleaved; inserted in that order, each row of the
        ``(source, time)`` indexes lands on another crane's leaf page. Grouped (a stable
        sort: a crane's rows keep their order), a crane's rows follow each other onto one
        page, and SQLite's share of a commit falls by about a fifth. ``executemany`` takes
        the interpreter lock back for each row it steps: in ``serve`` the writer has a process
        of its own (:mod:`cranesense.store.process`), so that lock is not the service's.
        """
        n = 0
        fixed = len(_FIELDS[table])
        for columns, parts in _merged(blocks).items():
            sql, keep = self._statement(table, columns)
            rows: Iterable[tuple] = itertools.chain.from_iterable(parts)
            if keep is not None:  # values of columns the table lacks are not stored
                rows = [(*r[:fixed], *(r[fixed + i] for i in keep)) for r in rows]
            rows = sorted(rows, key=order)  # one new list: the callers' blocks stay as they were
            self._db.executemany(sql, rows)
            n += len(rows)
            if latest is not None:
                for r in {r[0]: r[:fixed] for r in rows}.values():
                    held = latest.get(r[0])
                    if held is None or r[1] >= held[1]:
                        latest[r[0]] = r
        return n

    def _statement(self, table: str, columns: tuple[str, ...]) -> tuple[str, list[int] | None]:
        """The insert of ``table``'s rows with ``columns`` (cached), and which of the
        values to keep when some columns are not the table's (None: all)."""
        key = (table, columns)
        held = self._statements.get(key)
        if held is not None:
            return held
        known = set(self.sample_columns if table == "samples" else self.verdict_columns)
        keep = [i for i, c in enumerate(columns) if c in known]
        stored = [columns[i] for i in keep]
        fields = _FIELDS[table]
        names = ", ".join([*fields, *(f'"{c}"' for c in stored)])
        # the station is a literal: check_station allows no quote, and a bound parameter
        # would need a Python tuple per row; the value columns are checked names
        sql = (
            f"INSERT INTO {table} (station, {names}) VALUES ({_literal(self.station)}, "
            + ", ".join("?" * (len(fields) + len(stored)))
            + ")"
        )
        held = self._statements[key] = (sql, None if len(keep) == len(columns) else keep)
        return held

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


def _literal(text: str) -> str:
    """``text`` as an SQL string literal."""
    return "'" + text.replace("'", "''") + "'"


def _where(**equal: object) -> tuple[str, tuple]:
    """A ``WHERE`` clause for the given column values (None: any value)."""
    pairs = [(k, v) for k, v in equal.items() if v is not None]
    if not pairs:
        return " WHERE 1", ()
    return " WHERE " + " AND ".join(f"{k} = ?" for k, _ in pairs), tuple(v for _, v in pairs)
