"""The fleet database: many stations' samples, verdicts and events in one PostgreSQL.

:class:`PostgresStore` has :class:`~cranesense.store.database.SQLiteStore`'s interface, so the
service writes to either the same way, and the hot path only puts a batch on a queue. One writer
thread, with its own event loop and asyncpg connection, commits the batches: sample and verdict
rows by binary COPY into a temporary table, then ``INSERT ... SELECT ... ON CONFLICT DO NOTHING``
on the natural keys (:mod:`cranesense.store.schema`), so that a batch sent twice is stored once.

While the database is unreachable the writer keeps the batches in a bounded local
:class:`~cranesense.store.spool.Spool` and drains it, oldest first, once it is back; new batches
go behind the spooled ones until it is empty, so the order holds. A batch the spool cannot take
is dropped, counted (:attr:`PostgresStore.dropped`) and logged. Rows count as committed once
PostgreSQL has committed them; rows in the spool survive a crash of the service and are sent by
its next start.

The URL is ``postgresql://USER@HOST:PORT/DB[?sslmode=...]``; the password comes from a password
file (``PGPASSFILE`` or ``~/.pgpass`` in libpq's format, or ``password_file`` holding the password
alone), never from the URL. A host other than the loopback defaults to ``sslmode=verify-full``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import queue
import threading
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

import asyncpg

from cranesense.store.database import (
    _NAME,
    EventRow,
    SampleRow,
    StoreError,
    VerdictRow,
    check_station,
    default_station,
    latest_per_source,
)
from cranesense.store.rows import ROWS_OF_BLOCKS, Block
from cranesense.store.schema import (
    PARTITION_SPAN,
    PARTITIONED,
    SCHEMA_VERSION,
    migrations,
    partition_name,
)
from cranesense.store.spool import Spool

log = logging.getLogger("cranesense.store")

SCHEMES = ("postgresql", "postgres")
LOOPBACK = ("127.0.0.1", "localhost", "::1")
_LOCK_KEY = 0x6372616E  # advisory lock of schema changes ("cran")
_DRAIN_ROWS = 50_000
"""Spooled rows sent per transaction while draining."""


def is_postgres_url(db: str | os.PathLike) -> bool:
    """Whether ``--db`` names a PostgreSQL database rather than a SQLite file."""
    return isinstance(db, str) and db.split("://", 1)[0] in SCHEMES and "://" in db


def connect_options(url: str, password_file: str | Path | None = None) -> dict[str, Any]:
    """asyncpg's connection arguments for ``url``; :class:`StoreError` for what is wrong with it.

    Raises for a URL that is not ``postgresql://USER@HOST[:PORT]/DB``, carries a password, or
    names a password file that is missing.
    """
    try:
        parts = urlsplit(url)
        parts.port  # noqa: B018 (parsing it checks it)
    except ValueError as exc:
        raise StoreError(f"--db {_redact(url)}: not a PostgreSQL URL ({exc})") from None
    shape = "postgresql://USER@HOST:PORT/DB"
    if parts.scheme not in SCHEMES:
        raise StoreError(f"--db {_redact(url)}: not a PostgreSQL URL (give {shape})")
    if parts.password is not None:
        raise StoreError(
            f"--db {_redact(url)}: a password does not belong on the command line; "
            "put it in PGPASSFILE or --db-password-file"
        )
    database = parts.path.lstrip("/")
    if not parts.hostname or not parts.username or not database or "/" in database:
        raise StoreError(f"--db {_redact(url)}: give {shape}")
    query = dict(parse_qsl(parts.query))
    if parts.hostname not in LOOPBACK and "sslmode" not in query:
        query["sslmode"] = "verify-full"  # secure by default off this machine
    dsn = urlunsplit((parts.scheme, parts.netloc, parts.path, urlencode(query), ""))
    options: dict[str, Any] = {"dsn": dsn}
    if password_file is not None:
        path = Path(password_file)
        try:
            options["password"] = path.read_text().splitlines()[0]
        except (OSError, IndexError):
            raise StoreError(f"--db-password-file {path}: no such file, or it is empty") from None
    elif os.environ.get("PGPASSFILE"):
        path = Path(os.environ["PGPASSFILE"])
        if not path.is_file():
            raise StoreError(f"PGPASSFILE {path}: no such file")
        options["passfile"] = str(path)
    return options


def _redact(url: str) -> str:
    """``url`` without a password, should it hold one."""
    try:
        parts = urlsplit(url)
        if parts.password is not None:
            host = parts.hostname or ""
            netloc = f"{parts.username}:***@{host}" + (f":{parts.port}" if parts.port else "")
            return urlunsplit(parts._replace(netloc=netloc))
    except ValueError:
        pass
    return url


_CONNECTION_LOST = (
    OSError,
    TimeoutError,
    asyncpg.PostgresConnectionError,
    asyncpg.InterfaceError,
    asyncpg.CannotConnectNowError,
    asyncpg.exceptions.AdminShutdownError,
    asyncpg.exceptions.CrashShutdownError,
)


async def _connect(options: dict[str, Any], timeout: float) -> asyncpg.Connection:
    return await asyncpg.connect(**options, timeout=timeout)


async def migrate(
    conn: asyncpg.Connection, sample_columns: Sequence[str], verdict_columns: Sequence[str]
) -> None:
    """Bring the schema to the current version and add missing value columns (one at a time:
    services starting together wait for each other's lock)."""
    steps = migrations("postgres", sample_columns, verdict_columns)
    async with conn.transaction():
        await conn.execute("SELECT pg_advisory_xact_lock($1)", _LOCK_KEY)
        await conn.execute("CREATE TABLE IF NOT EXISTS cranesense_schema (version INTEGER)")
        version = await conn.fetchval("SELECT version FROM cranesense_schema")
        if version is None:
            await conn.execute("INSERT INTO cranesense_schema VALUES (0)")
            version = 0
        if version > len(steps):
            raise StoreError(
                f"schema version {version} is newer than this cranesense ({len(steps)})"
            )
        for v in range(version, len(steps)):
            for sql in steps[v]:
                await conn.execute(sql)
        await conn.execute("UPDATE cranesense_schema SET version = $1", len(steps))
        for table, columns in (("samples", sample_columns), ("verdicts", verdict_columns)):
            have = {
                r["column_name"]
                for r in await conn.fetch(
                    "SELECT column_name FROM information_schema.columns "
                    "WHERE table_schema = current_schema() AND table_name = $1",
                    table,
                )
            }
            for name in columns:
                if name not in have:
                    await conn.execute(f'ALTER TABLE {table} ADD COLUMN "{name}" DOUBLE PRECISION')


async def timescaledb_available(conn: asyncpg.Connection) -> bool:
    """Whether the server offers the TimescaleDB extension (detected, never required)."""
    return bool(
        await conn.fetchval("SELECT count(*) FROM pg_available_extensions WHERE name='timescaledb'")
    )


class PostgresStore:
    """Samples, verdicts and events of one station in the fleet's PostgreSQL.

    Parameters
    ----------
    url
        ``postgresql://USER@HOST:PORT/DB``; see :func:`connect_options`.
    sample_columns, verdict_columns
        Names of the value columns; missing ones are added.
    station
        This station's name, written into every row (default: the host name).
    spool
        Local spool file for batches while the database is away (None: no spool; an
        unreachable database is then an error at start, and batches are dropped, counted).
    spool_limit
        Most rows the spool holds.
    password_file
        A file holding the password alone (else ``PGPASSFILE``/``~/.pgpass``).
    commit_interval, batch_size
        As for :class:`~cranesense.store.database.SQLiteStore`.
    retry_interval
        Time between reconnection attempts [s].
    readonly
        Only read (reports, a read-only role): no migration, no writer, no spool.
    """

    fleet_wide = True
    """Many stations share the database: readers default to this store's station."""

    def __init__(
        self,
        url: str,
        sample_columns: Sequence[str] = (),
        verdict_columns: Sequence[str] = (),
        station: str | None = None,
        spool: str | Path | None = None,
        spool_limit: int = 5_000_000,
        password_file: str | Path | None = None,
        commit_interval: float = 0.05,
        batch_size: int = 20_000,
        retry_interval: float = 1.0,
        connect_timeout: float = 5.0,
        readonly: bool = False,
    ) -> None:
        for name in (*sample_columns, *verdict_columns):
            if not _NAME.match(name):
                raise ValueError(f"invalid column name {name!r}")
        self.url = url
        self.path = _redact(url)  # what messages name, as SQLiteStore's path
        self.station = check_station(station if station is not None else default_station())
        self.sample_columns = tuple(sample_columns)
        self.verdict_columns = tuple(verdict_columns)
        self.commit_interval = commit_interval
        self.batch_size = batch_size
        self.retry_interval = retry_interval
        self.connect_timeout = connect_timeout
        self._options = connect_options(url, password_file)
        self._queue: queue.Queue[Any] = queue.Queue()
        self._lock = threading.Lock()
        self._committed = {"samples": 0, "verdicts": 0, "events": 0}
        self.dropped = {"samples": 0, "verdicts": 0, "events": 0}
        """Rows lost because the database was away and the spool full (or absent)."""
        self.timescaledb = False
        self._loop = asyncio.new_event_loop()
        self._conn: asyncpg.Connection | None = None
        self._days: set[tuple[str, int]] = set()
        self._next_try = 0.0
        self._last_warning = -math.inf
        self._closed = False
        self.readonly = readonly
        self._reads = ThreadPoolExecutor(1, thread_name_prefix="store-reader")
        self._read_loop: asyncio.AbstractEventLoop | None = None
        self._read_conn: asyncpg.Connection | None = None
        if readonly:
            self._closed = True
            self._spool = None
            self._check_readable()
            return
        self._spool = Spool(spool, spool_limit) if spool is not None else None
        try:
            self._loop.run_until_complete(self._open())
        except _CONNECTION_LOST as exc:
            if self._spool is None:
                self._loop.close()
                raise StoreError(f"{self.path}: cannot connect ({_why(exc)})") from None
            log.warning("%s: cannot connect (%s); spooling to %s", self.path, _why(exc), spool)
            self._next_try = time.monotonic() + retry_interval
        except (asyncpg.PostgresError, StoreError) as exc:
            # a wrong password, database or role: a mistake to report, not an outage to ride out
            self._loop.close()
            if self._spool is not None:
                self._spool.close()
            raise StoreError(f"{self.path}: {_why(exc)}") from None
        self._writer = threading.Thread(target=self._run, name="store-writer", daemon=True)
        self._writer.start()

    def _check_readable(self) -> None:
        try:
            version = self._read("SELECT max(version) AS v FROM cranesense_schema")[0]["v"]
        except asyncpg.UndefinedTableError:
            version = None
        except asyncpg.PostgresError as exc:
            self._reads.shutdown()
            raise StoreError(f"{self.path}: {_why(exc)}") from None
        if version != SCHEMA_VERSION:
            self.close()
            raise StoreError(
                f"{self.path}: not a cranesense database of schema version {SCHEMA_VERSION} "
                f"(found {version}); a service writing to it migrates it"
            )

    # -- connecting -----------------------------------------------------------------------

    async def _open(self) -> None:
        conn = await _connect(self._options, self.connect_timeout)
        try:
            await migrate(conn, self.sample_columns, self.verdict_columns)
            self.timescaledb = await timescaledb_available(conn)
            for table in ("samples", "verdicts"):
                await conn.execute(
                    f"CREATE TEMP TABLE {table}_in (LIKE {table} INCLUDING DEFAULTS) "
                    "ON COMMIT DELETE ROWS"
                )
        except BaseException:
            await conn.close()
            raise
        self._conn = conn
        self._days.clear()  # another station may have pruned partitions meanwhile

    def _reconnect(self) -> bool:
        if self._conn is not None and not self._conn.is_closed():
            return True
        if time.monotonic() < self._next_try:
            return False
        self._conn = None
        try:
            self._loop.run_until_complete(self._open())
        except Exception as exc:
            self._next_try = time.monotonic() + self.retry_interval
            log.debug("%s: still unreachable (%s)", self.path, _why(exc))
            return False
        log.warning("%s: connected again; draining %d spooled rows", self.path, self.spooled)
        return True

    def _lose_connection(self, exc: BaseException) -> None:
        log.warning("%s: writing failed (%s); spooling", self.path, _why(exc))
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.terminate()
        self._next_try = time.monotonic() + self.retry_interval

    # -- the store interface --------------------------------------------------------------

    def add_samples(self, rows: Iterable[SampleRow]) -> None:
        """Queue accepted samples for the next commit."""
        self._put(("samples", list(rows)))

    def add_verdicts(self, rows: Iterable[VerdictRow]) -> None:
        self._put(("verdicts", list(rows)))

    def add_blocks(self, table: str, blocks: Iterable[Block]) -> None:
        """Queue rows of ``samples`` or ``verdicts`` laid out in
        :class:`~cranesense.store.rows.Block`\\ s (as the writer process takes them); they
        are copied as rows."""
        if table not in ROWS_OF_BLOCKS:
            raise ValueError(f"no blocks for table {table!r}")
        self._put((table, ROWS_OF_BLOCKS[table](blocks)))

    def add_event(self, row: EventRow) -> None:
        self._put(("events", [row]))

    def _put(self, item: tuple[str, list[Any]]) -> None:
        if self._closed:
            raise StoreError(f"{self.path}: the store is closed")
        self._queue.put(item)

    @property
    def committed(self) -> dict[str, int]:
        """Rows PostgreSQL has committed so far in this session, per table."""
        with self._lock:
            return dict(self._committed)

    @property
    def pending(self) -> int:
        """Batches queued and not yet committed or spooled."""
        return self._queue.qsize()

    @property
    def spooled(self) -> int:
        """Rows waiting in the local spool."""
        return self._spool.rows if self._spool is not None else 0

    @property
    def connected(self) -> bool:
        return self._conn is not None

    def flush(self, timeout: float = 10.0) -> None:
        """Block until everything queued before this call is committed or spooled."""
        done = threading.Event()
        self._put(("flush", [done]))
        if not done.wait(timeout):
            raise StoreError(f"{self.path}: flush did not finish in {timeout} s")

    def drain(self, timeout: float = 60.0) -> None:
        """Block until the spool is empty: everything queued is committed (or was dropped)."""
        deadline = time.monotonic() + timeout
        while True:
            self.flush(max(0.1, deadline - time.monotonic()))
            if not self.spooled:
                return
            if time.monotonic() > deadline:
                raise StoreError(
                    f"{self.path}: {self.spooled} rows still spooled after {timeout} s"
                )
            time.sleep(0.05)

    def close(self) -> None:
        """Commit (or spool) what is queued and disconnect."""
        if self.readonly:
            if not self._loop.is_closed():
                self._loop.close()
                self._reads.submit(self._close_reader).result()
                self._reads.shutdown()
            return
        if self._closed:
            return
        self.flush(max(10.0, 3 * self.connect_timeout))
        self._closed = True
        self._queue.put(None)
        self._writer.join()
        if self._conn is not None:
            self._loop.run_until_complete(self._conn.close())
        self._loop.close()
        if self._spool is not None:
            self._spool.close()
        self._reads.submit(self._close_reader).result()
        self._reads.shutdown()

    def __enter__(self) -> PostgresStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the writer thread ----------------------------------------------------------------

    def _run(self) -> None:
        stop = False
        while not stop:
            batch: dict[str, list[Any]] = {"samples": [], "verdicts": [], "events": []}
            flushes: list[threading.Event] = []
            waiting = self.spooled and self._conn is not None
            deadline = time.monotonic() + (0.0 if waiting else self.commit_interval)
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
            try:
                if n:
                    self._deliver(batch, n)
                if self.spooled and self._reconnect():
                    self._drain_some()
            except Exception as exc:  # never let the writer die: the next turn retries
                log.error("%s: store writer: %s", self.path, _why(exc))
            for event in flushes:
                event.set()

    def _deliver(self, batch: dict[str, list[Any]], n: int) -> None:
        if not self.spooled and self._reconnect():
            try:
                self._loop.run_until_complete(self._write(batch))
                return
            except Exception as exc:
                self._lose_connection(exc)
        if self._spool is not None and self._spool.append(batch):
            return
        with self._lock:
            for kind, rows in batch.items():
                self.dropped[kind] += len(rows)
        now = time.monotonic()
        if now - self._last_warning > 10.0:
            self._last_warning = now
            why = "the spool is full" if self._spool is not None else "there is no spool"
            log.warning(
                "%s: database away and %s: %d rows dropped so far",
                self.path,
                why,
                sum(self.dropped.values()),
            )

    def _drain_some(self) -> None:
        assert self._spool is not None
        last, batch = self._spool.oldest(_DRAIN_ROWS)
        if not last:
            return
        try:
            self._loop.run_until_complete(self._write(batch))
        except Exception as exc:
            self._lose_connection(exc)
            return
        self._spool.remove_through(last, sum(len(r) for r in batch.values()))
        if not self.spooled:
            log.warning("%s: spool drained", self.path)

    async def _write(self, batch: dict[str, list[Any]]) -> None:
        conn = self._conn
        assert conn is not None
        station = self.station
        await self._ensure_partitions(conn, batch)
        async with conn.transaction():
            if batch["samples"]:
                cols = self.sample_columns
                await self._copy(
                    conn,
                    "samples",
                    ["station", "source", "sequence", "sensor_time", "received_time", *cols],
                    [
                        (
                            station,
                            r.source,
                            r.sequence,
                            r.sensor_time,
                            r.received_time,
                            *map(r.values.get, cols),
                        )
                        for r in batch["samples"]
                    ],
                )
            if batch["verdicts"]:
                cols = self.verdict_columns
                await self._copy(
                    conn,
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
                    [
                        (
                            station,
                            r.source,
                            r.time,
                            r.verdict,
                            ",".join(r.criteria),
                            r.model_version,
                            json.dumps(list(r.reasons)) if r.reasons else "[]",
                            *map(r.values.get, cols),
                        )
                        for r in batch["verdicts"]
                    ],
                )
                await conn.executemany(
                    "INSERT INTO crane_state (station, source, time, verdict, criteria, reasons, "
                    "model_version) VALUES ($1, $2, $3, $4, $5, $6, $7) "
                    "ON CONFLICT (station, source) DO UPDATE SET time = excluded.time, "
                    "verdict = excluded.verdict, criteria = excluded.criteria, "
                    "reasons = excluded.reasons, model_version = excluded.model_version "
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
                await conn.executemany(
                    "INSERT INTO events (station, time, source, kind, detail) "
                    "VALUES ($1, $2, $3, $4, $5) ON CONFLICT DO NOTHING",
                    [
                        (station, r.time, r.source, r.kind, json.dumps(r.detail))
                        for r in batch["events"]
                    ],
                )
        with self._lock:
            for kind in self._committed:
                self._committed[kind] += len(batch[kind])

    @staticmethod
    async def _copy(
        conn: asyncpg.Connection, table: str, columns: list[str], records: list[tuple]
    ) -> None:
        # binary COPY cannot skip duplicates: it lands in the session's temporary table, and
        # the INSERT ... ON CONFLICT moves what is new (the temporary rows go at commit)
        await conn.copy_records_to_table(f"{table}_in", records=records, columns=columns)
        quoted = ", ".join(f'"{c}"' for c in columns)
        await conn.execute(
            f"INSERT INTO {table} ({quoted}) SELECT {quoted} FROM {table}_in ON CONFLICT DO NOTHING"
        )

    async def _ensure_partitions(self, conn: asyncpg.Connection, batch: dict) -> None:
        """Create the daily partitions the batch's rows fall into (once per day and table)."""
        need = set()
        for table, column in PARTITIONED.items():
            for day in {math.floor(getattr(r, column) / PARTITION_SPAN) for r in batch[table]}:
                if (table, day) not in self._days:
                    need.add((table, day))
        if not need:
            return
        async with conn.transaction():
            await conn.execute("SELECT pg_advisory_xact_lock($1)", _LOCK_KEY)
            for table, day in sorted(need):
                await conn.execute(
                    f"CREATE TABLE IF NOT EXISTS {partition_name(table, day)} PARTITION OF "
                    f"{table} FOR VALUES FROM ({day * PARTITION_SPAN!r}) "
                    f"TO ({(day + 1) * PARTITION_SPAN!r})"
                )
        self._days |= need

    # -- reading --------------------------------------------------------------------------

    def _read(self, sql: str, *args: Any) -> list[dict[str, Any]]:
        return self._reads.submit(self._fetch, sql, args).result()

    def _fetch(self, sql: str, args: tuple) -> list[dict[str, Any]]:
        if self._read_loop is None:
            self._read_loop = asyncio.new_event_loop()
        for attempt in (1, 2):
            try:
                if self._read_conn is None or self._read_conn.is_closed():
                    self._read_conn = self._read_loop.run_until_complete(
                        _connect(self._options, self.connect_timeout)
                    )
                rows = self._read_loop.run_until_complete(self._read_conn.fetch(sql, *args))
                return [dict(r) for r in rows]
            except _CONNECTION_LOST as exc:
                self._read_conn = None
                if attempt == 2:
                    raise StoreError(f"{self.path}: cannot read ({_why(exc)})") from None
            except (
                asyncpg.InvalidPasswordError,
                asyncpg.InvalidAuthorizationSpecificationError,
                asyncpg.InvalidCatalogNameError,
            ) as exc:
                raise StoreError(f"{self.path}: {_why(exc)}") from None
        raise AssertionError("unreachable")

    def _close_reader(self) -> None:
        if self._read_loop is None:
            return
        if self._read_conn is not None and not self._read_conn.is_closed():
            self._read_loop.run_until_complete(self._read_conn.close())
        self._read_loop.close()

    def count(self, table: str, source: int | None = None, station: str | None = None) -> int:
        """Rows in ``samples``, ``verdicts`` or ``events`` (every station if None)."""
        if table not in self._committed:
            raise ValueError(f"no table {table!r}")
        where, args = _where(source=source, station=station)
        return self._read(f"SELECT count(*) AS n FROM {table}{where}", *args)[0]["n"]

    def samples(
        self,
        source: int,
        start: float = -math.inf,
        end: float = math.inf,
        station: str | None = None,
    ) -> list[dict[str, Any]]:
        """Samples of one source between two sensor times, oldest first."""
        return self._select("samples", "sensor_time", source, start, end, station)

    def verdicts(
        self,
        source: int,
        start: float = -math.inf,
        end: float = math.inf,
        station: str | None = None,
    ) -> list[dict[str, Any]]:
        return self._select("verdicts", "time", source, start, end, station)

    def events(self, kind: str | None = None, station: str | None = None) -> list[dict[str, Any]]:
        where, args = _where(kind=kind, station=station)
        rows = self._read(f"SELECT * FROM events{where} ORDER BY time", *args)
        return [r | {"detail": json.loads(r["detail"])} for r in rows]

    def fleet(self) -> list[dict[str, Any]]:
        """Every station's cranes with their latest stored verdict."""
        rows = self._read("SELECT * FROM crane_state ORDER BY station, source")
        return [r | {"reasons": json.loads(r["reasons"])} for r in rows]

    def stations(self) -> list[str]:
        return [r["station"] for r in self._read("SELECT DISTINCT station FROM crane_state")]

    def _select(
        self, table: str, column: str, source: int, start: float, end: float, station: str | None
    ) -> list[dict[str, Any]]:
        where, args = _where(source=source, station=station)
        n = len(args)
        return self._read(
            f"SELECT * FROM {table}{where} AND {column} BETWEEN ${n + 1} AND ${n + 2} "
            f"ORDER BY {column}",
            *args,
            max(start, -1e300),
            min(end, 1e300),
        )

    def prune(self, before: float) -> dict[str, int]:
        """Delete rows older than ``before`` (Unix time [s]): whole daily partitions are
        dropped, the rest deleted. The rows (or, for dropped partitions, -1) per table."""
        self.flush()
        return self._reads.submit(self._prune, before).result()

    def _prune(self, before: float) -> dict[str, int]:
        self._fetch("SELECT 1", ())  # connect
        return self._read_loop.run_until_complete(self._prune_async(self._read_conn, before))  # type: ignore[union-attr, arg-type]

    async def _prune_async(self, conn: asyncpg.Connection, before: float) -> dict[str, int]:
        gone: dict[str, int] = {}
        async with conn.transaction():
            await conn.execute("SELECT pg_advisory_xact_lock($1)", _LOCK_KEY)
            for table, column in PARTITIONED.items():
                parts = await conn.fetch(
                    "SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid "
                    "WHERE i.inhparent = $1::regclass",
                    table,
                )
                dropped = 0
                for (name,) in parts:
                    day = int(name.rsplit("_d", 1)[1])
                    if (day + 1) * PARTITION_SPAN <= before:
                        dropped += await conn.fetchval(f"SELECT count(*) FROM {name}")
                        await conn.execute(f"DROP TABLE {name}")
                status = await conn.execute(f"DELETE FROM {table} WHERE {column} < $1", before)
                gone[table] = dropped + int(status.split()[-1])
            status = await conn.execute("DELETE FROM events WHERE time < $1", before)
            gone["events"] = int(status.split()[-1])
            await conn.execute("DELETE FROM crane_state WHERE time < $1", before)
        return gone


def _where(**equal: object) -> tuple[str, tuple]:
    pairs = [(k, v) for k, v in equal.items() if v is not None]
    if not pairs:
        return " WHERE true", ()
    clause = " AND ".join(f"{k} = ${i + 1}" for i, (k, _) in enumerate(pairs))
    return " WHERE " + clause, tuple(v for _, v in pairs)


def _why(exc: BaseException) -> str:
    """An error in one line, without asyncpg's details."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text
