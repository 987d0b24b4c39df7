"""The store's writer in a process of its own, fed by the service over a socket pair.

Inserting thousands of rows a second is Python work (laying out parameters, stepping
statements) that holds the interpreter lock: as a thread of the service it takes the lock
from the event loop a fifth of the time at 50 cranes. :class:`StoreProcess` is the store the
service sees instead: ``add_samples`` / ``add_verdicts`` / ``add_event`` pickle their rows and
send them to a child process (``python -m cranesense.store.process``, fork and exec, so
nothing of the service's threads or locks is copied), which hands them to the real store
(:func:`~cranesense.store.open.open_store`: SQLite or PostgreSQL) and sends back what has
been committed. The socket is blocking with a large buffer: if the child ever falls that far
behind, the service waits rather than losing rows.

A row counts as committed (:attr:`StoreProcess.committed`) only once the child's store has
committed it. When the service dies (``kill -9``) the child reads end-of-file, commits what it
received and exits; it ignores SIGINT and SIGTERM, which reach the whole process group when
an operator stops the service, so that the service's own orderly stop decides. Reads (the
live page's history, the fleet) go to a store opened read-only in the service's process on
first use: SQLite in WAL mode and PostgreSQL both let a reader work beside the writer.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterable, Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from cranesense.store.database import EventRow, StoreError
from cranesense.store.rows import BLOCKS, ROWS_OF_BLOCKS, SampleRow, VerdictRow

SOCKET_BUFFER = 8 << 20
"""Asked-for socket buffer [bytes]: seconds of rows at 50 cranes before a send waits."""
REPORT_PERIOD = 0.05
"""How often the child reports its commits when there is something new [s]."""
CHILD_NICENESS = 10
"""How much lower than the service the writer asks to be scheduled (as the publishers)."""
START_TIMEOUT = 60.0
"""Longest wait for the child to open its store [s]."""
STATUS = ("spooled", "dropped", "connected", "timescaledb")
"""Attributes of the child's store copied to the parent (PostgreSQL's outage figures)."""
READS = ("count", "samples", "verdicts", "events", "fleet", "stations", "prune")
"""Methods served by the read-only store in the service's process."""


class StoreProcess:
    """A store (:func:`~cranesense.store.open.open_store`'s arguments) written by a child
    process; the writing methods and :attr:`committed` of
    :class:`~cranesense.store.database.SQLiteStore`, reads on a read-only copy.

    Raises :class:`~cranesense.store.database.StoreError` (one line) when the store cannot
    be opened.
    """

    def __init__(
        self,
        db: str | Path,
        sample_columns: Sequence[str] = (),
        verdict_columns: Sequence[str] = (),
        station: str | None = None,
        spool: str | Path | None = None,
        password_file: str | Path | None = None,
    ) -> None:
        self._args = {
            "db": str(db),
            "sample_columns": tuple(sample_columns),
            "verdict_columns": tuple(verdict_columns),
            "station": station,
            "password_file": None if password_file is None else str(password_file),
        }
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        for s in (ours, theirs):
            _grow_buffers(s)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "cranesense.store.process", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
                stdin=subprocess.DEVNULL,
            )
        finally:
            theirs.close()
        self._sock = ours  # kept for shutdown(): the child then reads end-of-file
        self._conn = Connection(os.dup(ours.fileno()))
        self._send_lock = threading.Lock()
        self._conn.send({**self._args, "spool": None if spool is None else str(spool)})
        if not self._conn.poll(START_TIMEOUT):
            self.proc.kill()
            raise StoreError(f"{db}: the store process did not start in {START_TIMEOUT:.0f} s")
        try:
            reply = self._conn.recv()
        except EOFError:
            reply = ("error", f"{db}: the store process ended at start ({self.proc.wait()})")
        if reply[0] == "error":
            self.proc.wait()
            self._conn.close()
            self._sock.close()
            raise StoreError(reply[1])
        _, self.path, self.station, self.fleet_wide, status = reply
        self._committed = {"samples": 0, "verdicts": 0, "events": 0}
        self._status: dict[str, Any] = status
        self._error: str | None = None
        self._closed = False
        self._flushes: dict[int, threading.Event] = {}
        self._tokens = iter(range(1, 1 << 62))
        self._reader: Any = None
        self._reader_lock = threading.Lock()
        self._listener = threading.Thread(target=self._listen, name="store-reports", daemon=True)
        self._listener.start()

    # -- writing --------------------------------------------------------------------------

    def add_samples(self, rows: Iterable[SampleRow]) -> None:
        """Send accepted samples to the writer."""
        self._send_bytes(encode_rows("samples", rows))

    def add_verdicts(self, rows: Iterable[VerdictRow]) -> None:
        self._send_bytes(encode_rows("verdicts", rows))

    def add_event(self, row: EventRow) -> None:
        self._send_bytes(encode_rows("events", [row]))

    def add_pickled(self, data: bytes | memoryview) -> None:
        """Send rows another process encoded with :func:`encode_rows` (a service worker's,
        forwarded without unpickling)."""
        self._send_bytes(data)

    def _send(self, item: tuple) -> None:
        self._send_bytes(pickle.dumps(item, pickle.HIGHEST_PROTOCOL))

    def _send_bytes(self, data: bytes | memoryview) -> None:
        if self._error is not None:
            raise StoreError(self._error)
        if self._closed:
            raise StoreError(f"{self.path}: the store is closed")
        try:
            with self._send_lock:
                self._conn.send_bytes(data)
        except OSError as exc:
            self._error = f"{self.path}: the store process is gone ({exc})"
            raise StoreError(self._error) from None

    @property
    def committed(self) -> dict[str, int]:
        """Rows the child's store has committed so far in this session, per table."""
        return dict(self._committed)

    @property
    def pending(self) -> int:
        """Flushes asked for and not yet answered (the rows themselves are in the socket)."""
        return len(self._flushes)

    def __getattr__(self, name: str) -> Any:
        # the outage figures of a PostgreSQL store, as the child last reported them
        if name in STATUS and name in self.__dict__.get("_status", {}):
            return self._status[name]
        if name in READS:
            return getattr(self._reading(), name)
        raise AttributeError(name)

    def flush(self, timeout: float = 10.0) -> None:
        """Block until everything sent before this call is committed."""
        token = next(self._tokens)
        done = self._flushes[token] = threading.Event()
        self._send(("flush", token))
        try:
            if not done.wait(timeout):
                raise StoreError(f"{self.path}: flush did not finish in {timeout} s")
        finally:
            self._flushes.pop(token, None)
        if self._error is not None:
            raise StoreError(self._error)

    def close(self) -> None:
        """Commit what was sent, stop the child and close the reader."""
        if self._closed:
            return
        try:
            if self._error is None:
                self.flush(60.0)
        finally:
            self._closed = True
            with contextlib.suppress(OSError):  # the child reads end-of-file, closes, exits
                self._sock.shutdown(socket.SHUT_WR)
            try:
                self.proc.wait(60.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self._listener.join(5.0)
            self._conn.close()
            self._sock.close()
            if self._reader is not None:
                self._reader.close()

    def __enter__(self) -> StoreProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the child's reports --------------------------------------------------------------

    def _listen(self) -> None:
        while True:
            try:
                kind, *rest = self._conn.recv()
            except (EOFError, OSError):
                if not self._closed and self._error is None:
                    self._error = f"{self.path}: the store process ended ({self.proc.wait()})"
                for event in list(self._flushes.values()):
                    event.set()
                return
            if kind == "committed":
                self._committed, self._status = rest
            elif kind == "flushed":
                self._committed, self._status = rest[1], rest[2]
                event = self._flushes.get(rest[0])
                if event is not None:
                    event.set()
            elif kind == "error":
                self._error = rest[0]

    def _reading(self) -> Any:
        with self._reader_lock:
            if self._reader is None:
                from cranesense.store.open import open_store

                self._reader = open_store(**self._args, readonly=True)
            return self._reader


# Linux's values where Python does not name them (beyond wmem_max/rmem_max: CAP_NET_ADMIN)
_FORCE = {"SO_SNDBUFFORCE": 32, "SO_RCVBUFFORCE": 33} if sys.platform == "linux" else {}


TABLES = ("samples", "verdicts", "events")
"""The tables the writer takes rows of."""


def encode_rows(table: str, rows: Iterable[tuple]) -> bytes:
    """The writer's message for ``rows`` of ``table`` (one of :data:`TABLES`).

    Samples and verdicts go as :class:`~cranesense.store.rows.Block`\\ s (no dict per row,
    inserted as they come), events as plain tuples: pickling a named tuple calls its Python
    ``__getnewargs__`` per row, and unpickling it its ``__new__``.
    """
    if table not in TABLES:
        raise ValueError(f"no table {table!r} in the store")
    payload = BLOCKS[table](rows) if table in BLOCKS else list(map(tuple, rows))
    return pickle.dumps((table, payload), pickle.HIGHEST_PROTOCOL)


def decode_rows(table: str, payload: Any) -> list:
    """The store rows of an :func:`encode_rows` message's ``(table, payload)``."""
    if table in ROWS_OF_BLOCKS:
        return ROWS_OF_BLOCKS[table](payload)
    return [EventRow._make(r) for r in payload]


def _grow_buffers(sock: socket.socket) -> None:
    for opt in ("SO_SNDBUFFORCE", "SO_RCVBUFFORCE"):
        try:
            force = getattr(socket, opt, None) or _FORCE[opt]
            sock.setsockopt(socket.SOL_SOCKET, force, SOCKET_BUFFER)
        except (KeyError, OSError):
            plain = socket.SO_SNDBUF if opt.startswith("SO_SND") else socket.SO_RCVBUF
            try:
                sock.setsockopt(socket.SOL_SOCKET, plain, SOCKET_BUFFER)
            except OSError:
                pass


# -- the child ----------------------------------------------------------------------------


def _status(store: Any) -> dict[str, Any]:
    out = {}
    for name in STATUS:
        value = getattr(store, name, None)
        if value is not None:
            out[name] = dict(value) if isinstance(value, dict) else value
    return out


def _child(fd: int) -> None:
    from cranesense.store.open import open_store

    # the service's orderly stop decides when we end (end-of-file), not a signal to the group
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # when the cores are busy the verdict path goes first: rows wait in the socket's buffer
    with contextlib.suppress(OSError, AttributeError):  # AttributeError: no os.nice (Windows)
        os.nice(CHILD_NICENESS)
    conn = Connection(fd)
    try:
        args = conn.recv()
    except EOFError:
        return
    try:
        store = open_store(**args)
    except Exception as exc:  # what stops the store opening comes back as one line
        conn.send(("error", str(exc) if isinstance(exc, StoreError) else f"{args['db']}: {exc}"))
        return
    fleet_wide = bool(getattr(store, "fleet_wide", False))
    conn.send(("ready", str(store.path), store.station, fleet_wide, _status(store)))
    lock = threading.Lock()
    stop = threading.Event()

    def send(msg: tuple) -> None:
        with lock:
            try:
                conn.send(msg)
            except OSError:
                stop.set()

    def report() -> None:
        last = None
        while not stop.wait(REPORT_PERIOD):
            now = (store.committed, _status(store))
            if now != last:
                send(("committed", *now))
                last = now

    reporter = threading.Thread(target=report, name="store-report", daemon=True)
    reporter.start()
    parent = os.getppid()
    try:
        while True:
            try:
                if not conn.poll(1.0):
                    if os.getppid() != parent:  # the service is gone and nobody closed the pipe
                        break
                    continue
                kind, rows = pickle.loads(conn.recv_bytes())
            except (EOFError, OSError):
                break
            try:
                if kind == "flush":
                    store.flush(60.0)
                    send(("flushed", rows, store.committed, _status(store)))
                elif kind == "events":
                    for row in decode_rows(kind, rows):
                        store.add_event(row)
                else:
                    store.add_blocks(kind, rows)
            except StoreError as exc:
                send(("error", str(exc)))
                break
    finally:
        stop.set()
        reporter.join()
        try:
            store.close()
        except StoreError as exc:
            print(f"cranesense store: {exc}", file=sys.stderr)
        with contextlib.suppress(OSError):
            conn.send(("committed", store.committed, _status(store)))
        conn.close()


if __name__ == "__main__":
    _child(int(sys.argv[1]))
    sys.stderr.flush()
    os._exit(0)  # a daemon thread of the store (PostgreSQL's reader) must not hold the exit
