"""The service on every core: cranes steered to worker processes by id, one store.

The parent process owns the UDP port, the database (its single writer), the HTTP API, the live
page and ``/metrics``. Each crane's datagrams go to worker ``crane_id % N`` (the id read from
the fixed header at offset 8, no checks: the worker checks CRC, HMAC and sequence), so a crane
always lands on the same worker, and on the same one again after a restart. Two ways
(``steering``):

* ``"kernel"`` (Linux, the default): the parent binds N sockets to the port with
  ``SO_REUSEPORT`` and a classic BPF program that picks socket ``crane_id % N`` for each
  datagram (:func:`~cranesense.stream.sockets.bind_steered`); worker i reads share i itself.
  The kernel's own hash of the sender's address and port would put cranes behind one gateway
  socket on one worker and split a few cranes unevenly; the program reads the crane id
  instead. The parent holds every share for the whole run and reads none: while a worker
  restarts its cranes' datagrams wait in its share, and no crane moves to another worker.
* ``"dispatcher"`` (elsewhere, or asked for): the parent reads the port and forwards each
  datagram unchanged to its worker over loopback UDP, behind the kernel's stamp of its arrival
  at the port, so the worker times its latency and its crane's silence from then; a worker takes
  datagrams from the dispatcher's address alone. Each worker also holds the port's socket, only
  to peek at it: when the parent is held up (a long HTTP request, a stopped process) the backlog
  builds there, and a worker that counted its cranes' silence to the present would find them
  all stale and start them over as the backlog arrives. Forwarding costs the parent one
  ``recv`` and one ``sendto`` per datagram (docs/fusion.md has the figures).

Each worker is a full :class:`~cranesense.stream.service.CraneService`; its store is a
:class:`RemoteStore` that hands every accepted sample, verdict and event to the parent through a
pipe (the parent forwards the bytes to its writer), and its HTTP API listens on a UNIX socket in
a private folder (mode 0700) that only the parent reads.

A worker that dies (even ``kill -9``) is seen at once through its process sentinel: its cranes
are shown UNKNOWN (and an UNKNOWN verdict is stored for each) until the restarted worker judges
their data again. What it had handed to the pipe is committed by the parent; nothing the parent
committed is touched by a worker's death.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import multiprocessing
import os
import pickle
import shutil
import signal
import socket
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from multiprocessing.connection import Connection
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows
    fcntl = None  # type: ignore[assignment]

import aiohttp
from aiohttp import web
from prometheus_client.parser import text_string_to_metric_families

from cranesense.safety import Verdict
from cranesense.store.database import EventRow, VerdictRow
from cranesense.store.process import decode_rows, encode_rows
from cranesense.stream import protocol as proto
from cranesense.stream.service import DRAIN, FORWARD_STAMP, CraneService, ServiceConfig
from cranesense.stream.sockets import (
    ANCILLARY_SIZE,
    arrival_time,
    bind_steered,
    bind_udp,
    receive_drops,
    stamp_arrivals,
)
from cranesense.stream.sockets import dumps as _dumps

STEERING = ("kernel", "dispatcher")
"""How a crane's datagrams reach its worker (see :class:`WorkerPool`)."""
CRANE_ID = slice(8, 12)
"""Where a datagram's crane id lies (``<u4`` after magic, version, type and flags)."""
POLL = 0.1
"""How often the parent refreshes its view of the workers' cranes while it is read (the live
page's rate) [s]; once a second otherwise, when only a worker's death would show it."""
WATCHED = 2.0
"""A view read within this long is being watched [s]."""
log = logging.getLogger(__name__)
COUNTER_SUFFIXES = ("_total", "_bucket", "_sum", "_count")
SOCKET_FULL = ("cranesense_datagrams_dropped_total", (("reason", "socket_full"),))
"""The metric key of the datagrams the kernel dropped, a socket's buffer full."""
ACCEPTED = ("cranesense_datagrams_accepted_total", ())
"""The metric key of the accepted datagrams."""
REJECTED = "cranesense_datagrams_rejected_total"
"""The metric name of the rejected datagrams (one key per ``reason`` label)."""


def default_workers(cores: int | None = None) -> int:
    """One worker per core, leaving one core for the store when there are more than two.

    Parameters
    ----------
    cores
        Cores of the machine (default: ``os.cpu_count()``).
    """
    n = cores if cores is not None else (os.cpu_count() or 1)
    return max(1, n - 1 if n > 2 else n)


_TABLES = {"samples": b"s", "verdicts": b"v", "events": b"e"}
_CRANES, _READY = b"c", b"r"
_FORWARDED = frozenset(_TABLES.values())


PIPE_BUFFER = 8 << 20
"""Asked-for size of a worker's pipe to the parent [bytes] (1 MiB, Linux's most without
privilege, if refused): the worker writes a batch's rows and goes on while the parent, busy
with the port or waiting for its interpreter lock, reads them a few milliseconds later. The
64 KiB a pipe holds by default filled with each batch of 40 fused cranes and held the worker
in ``write`` for a fifth of its time."""


def _grow_pipe(conn: Connection) -> None:
    if fcntl is None or not hasattr(fcntl, "F_SETPIPE_SZ"):
        return
    for size in (PIPE_BUFFER, 1 << 20):
        try:
            fcntl.fcntl(conn.fileno(), fcntl.F_SETPIPE_SZ, size)
            return
        except OSError:
            continue


def _message(kind: bytes, payload: Any) -> bytes:
    """One message on a worker's pipe: a kind byte, then the pickled payload (a table's rows
    are :func:`~cranesense.store.process.encode_rows`' bytes instead, which the parent hands
    to its writer without unpickling them)."""
    return kind + pickle.dumps(payload, pickle.HIGHEST_PROTOCOL)


def read_message(data: bytes) -> tuple[str, Any]:
    """``(kind, payload)`` of a worker's message: a table name with its rows as store rows,
    ``"cranes"`` with new crane ids, or ``"ready"`` with the worker's port."""
    kind, payload = data[:1], pickle.loads(memoryview(data)[1:])
    if kind == _CRANES:
        return "cranes", payload
    if kind == _READY:
        return "ready", payload
    table, rows = payload
    return table, decode_rows(table, rows)


class RemoteStore:
    """A worker's store: every row goes to the parent, which alone writes the database.

    Rows go in the writer's own encoding (:func:`~cranesense.store.process.encode_rows`), and
    each crane's id once, with its first samples: the parent knows every worker's cranes
    without asking.

    Parameters
    ----------
    conn
        The worker's sending end of its pipe to the parent.
    """

    def __init__(self, conn: Connection) -> None:
        self._conn = conn
        self._handed = {"samples": 0, "verdicts": 0, "events": 0}
        self._cranes: set[int] = set()
        self.path = "parent"

    def _send(self, table: str, rows: list) -> None:
        # a blocking send: if the parent falls behind, the worker waits rather than losing rows
        self._conn.send_bytes(_TABLES[table] + encode_rows(table, rows))
        self._handed[table] += len(rows)

    def add_samples(self, rows) -> None:
        rows = list(rows)
        new = {r[0] for r in rows}
        new -= self._cranes
        if new:  # before its rows: the parent knows the crane when they are committed
            self._conn.send_bytes(_message(_CRANES, sorted(new)))
            self._cranes |= new
        self._send("samples", rows)

    def add_verdicts(self, rows) -> None:
        self._send("verdicts", list(rows))

    def add_event(self, row: EventRow) -> None:
        self._send("events", [row])

    def ready(self, port: int) -> None:
        """Tell the parent the worker listens on ``port``."""
        self._conn.send_bytes(_message(_READY, port))

    @property
    def committed(self) -> dict[str, int]:
        """Rows handed to the parent (which commits them)."""
        return dict(self._handed)

    def flush(self, timeout: float = 10.0) -> None:
        """Nothing to wait for: every row is in the pipe once ``add_*`` returned."""

    def close(self) -> None:
        self._conn.close()


Builder = Callable[[], tuple[Any, Any, Any]]
"""Makes a worker's ``(estimator, crane spec, advisor or None)`` in the worker process."""


def _worker_main(
    index: int,
    build: Builder,
    config: ServiceConfig,
    http_path: str,
    conn: Connection,
    upstream: socket.socket | None = None,
    port_socket: socket.socket | None = None,
) -> None:
    """A worker process: one :class:`CraneService` until SIGTERM or its parent is gone.

    ``upstream`` is the dispatcher's socket, only ever peeked at: while datagrams wait there
    the worker is behind, not its cranes silent (see ``CraneService._watch_stale``).
    ``port_socket`` is the worker's own share of the port when the kernel steers the
    cranes (then there is no dispatcher and no ``upstream``).
    """
    import gc

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the parent, which stops us
    estimator, crane, advisor = build()
    store = RemoteStore(conn)
    wconfig = replace(
        config, listen=("127.0.0.1", 0), http=None, http_ssl=None, http_path=http_path
    )

    async def run() -> None:
        service = CraneService(estimator, crane, store, wconfig, advisor=advisor)
        service.upstream = upstream
        service.port_socket = port_socket

        def routes(app: web.Application) -> None:
            async def snapshot(request: web.Request) -> web.Response:
                return web.json_response(service.snapshot(), dumps=_dumps)

            app.router.add_get("/snapshot", snapshot)

        service.add_routes(routes)
        await service.start()
        gc.collect()
        gc.freeze()
        store.ready(service.listen_address[1])
        done = asyncio.Event()
        loop = asyncio.get_running_loop()
        loop.add_signal_handler(signal.SIGTERM, done.set)
        parent = os.getppid()
        while not done.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(done.wait(), 0.5)
            if os.getppid() != parent:  # the parent died: nobody commits our rows any more
                break
        await service.stop()

    try:
        asyncio.run(run())
    finally:
        with contextlib.suppress(OSError):
            conn.close()


@dataclass
class _Worker:
    index: int
    process: Any = None
    port: int | None = None
    alive: bool = False
    restarts: int = 0
    reader: threading.Thread | None = None
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    cranes: set[int] = field(default_factory=set)
    cards: dict[int, dict] = field(default_factory=dict)
    metrics: dict[tuple, float] = field(default_factory=dict)
    health: dict = field(default_factory=dict)
    died: float | None = None
    down_reason: str = ""
    ever_ready: bool = False


class WorkerPool:
    """``N`` worker processes behind one UDP port, one store, one HTTP API.

    Parameters
    ----------
    build
        Picklable callable making a worker's estimator, crane spec and advisor.
    store
        The database; only this process writes it.
    config
        The service configuration (``listen``, ``http`` and ``http_ssl`` are the parent's).
    workers
        Number of worker processes (at least 2; one is :class:`CraneService` alone).
    model_version
        The model's version, for the parent's events.
    limits
        The crane's safety limits, for the live page.
    steering
        ``"kernel"``: each worker holds a socket of the port and the kernel picks it by crane
        id (:func:`~cranesense.stream.sockets.bind_steered`), the dispatcher where the system
        cannot; ``"dispatcher"``: this process reads the port and forwards each datagram.
    """

    def __init__(
        self,
        build: Builder,
        store: Any,
        config: ServiceConfig,
        workers: int,
        model_version: int = 0,
        limits: dict | None = None,
        steering: str = "kernel",
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        if steering not in STEERING:
            raise ValueError(f"steering must be one of {', '.join(STEERING)}, got {steering!r}")
        self.steering = steering
        self.build = build
        self.store = store
        self.config = config
        self.model_version = model_version
        self.limits = limits or {}
        self.workers = [_Worker(i) for i in range(workers)]
        self.dropped: dict[str, int] = defaultdict(int)
        self.retired: dict[tuple, float] = defaultdict(float)
        self._ctx = multiprocessing.get_context("spawn")
        self._dir = ""
        self._sock: socket.socket | None = None
        self._out: socket.socket | None = None
        self._steered: list[socket.socket] | None = None
        self._stamped = False
        self._http: web.AppRunner | None = None
        self._client: dict[int, aiohttp.ClientSession] = {}
        self._poll: asyncio.Task | None = None
        self._watched = -math.inf  # when the view was last read
        self._stopping = False
        self._serving = False
        self._started = 0.0
        self._route_hooks: list[Callable[[web.Application], None]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self.listen_address: tuple[str, int] | None = None
        self.http_address: tuple[str, int] | None = None

    # -- life cycle -----------------------------------------------------------------------

    async def start(self, timeout: float = 120.0) -> None:
        """Start the workers, then listen; returns once every worker is ready."""
        self._loop = asyncio.get_running_loop()
        self._started = time.monotonic()
        self._dir = tempfile.mkdtemp(prefix="cranesense-workers-")  # mode 0700
        listen, buffer = self.config.listen, self.config.receive_buffer
        if self.steering == "kernel":
            self._steered = bind_steered(listen, buffer, len(self.workers), CRANE_ID.start)
            if self._steered is None:
                log.warning("the kernel cannot steer cranes to workers here: a dispatcher does")
                self.steering = "dispatcher"
        if self._steered is not None:
            # this process holds every share of the port for the whole run: a worker's
            # datagrams wait in its share while it restarts, and no crane moves to another
            self.listen_address = self._steered[0].getsockname()[:2]
        else:
            sock = self._sock = bind_udp(listen, buffer)
            self.listen_address = sock.getsockname()[:2]
            self._stamped = stamp_arrivals(sock)
            out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            out.setblocking(False)
            with contextlib.suppress(OSError):
                out.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, buffer)
            out.bind(("127.0.0.1", 0))  # the workers take datagrams from this address alone
            self._out = out
        for w in self.workers:
            self._spawn(w)
        waits = [asyncio.ensure_future(w.ready.wait()) for w in self.workers]
        try:
            async with asyncio.timeout(timeout):
                while not all(w.alive for w in self.workers):
                    failed = [w for w in self.workers if w.process.exitcode is not None]
                    if failed:  # a worker that cannot start would only crash again
                        w = failed[0]
                        raise RuntimeError(
                            f"worker {w.index} exited while starting (exit {w.process.exitcode})"
                        )
                    await asyncio.wait(waits, timeout=0.1)
        finally:
            for t in waits:
                t.cancel()
        if self._sock is not None:
            self._loop.add_reader(self._sock.fileno(), self._drain)
        if self.config.http is not None:
            self._http = web.AppRunner(self._app(), access_log=None, shutdown_timeout=2.0)
            await self._http.setup()
            site = web.TCPSite(self._http, *self.config.http, ssl_context=self.config.http_ssl)
            await site.start()
            self.http_address = site._server.sockets[0].getsockname()[:2]  # type: ignore[union-attr]
        self._poll = asyncio.create_task(self._poll_workers())
        self._serving = True
        self.store.add_event(
            EventRow(
                time.time(),
                None,
                "start",
                {"model": self.model_version, "workers": len(self.workers)},
            )
        )

    async def stop(self) -> None:
        """Stop receiving, stop every worker (each judges what it holds), commit, flush."""
        self._stopping = True
        if self._sock is not None:
            self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = None
        if self._poll is not None:
            self._poll.cancel()
        for w in self.workers:
            if w.process is not None:
                with contextlib.suppress(OSError, ValueError):
                    self._loop.remove_reader(w.process.sentinel)
                if w.process.is_alive():
                    w.process.terminate()
        for w in self.workers:
            if w.process is not None:
                await asyncio.to_thread(w.process.join, 20.0)
                if w.process.is_alive():
                    w.process.kill()
                    await asyncio.to_thread(w.process.join, 5.0)
            if w.reader is not None:  # ends at the pipe's end: every row handed over is queued
                await asyncio.to_thread(w.reader.join, 10.0)
        for client in self._client.values():
            await client.close()
        if self._http is not None:
            await self._http.cleanup()
        if self._out is not None:
            self._out.close()
        for share in self._steered or ():
            share.close()
        shutil.rmtree(self._dir, ignore_errors=True)
        self.store.add_event(EventRow(time.time(), None, "stop", {}))
        await asyncio.to_thread(self.store.flush)

    def _spawn(self, w: _Worker) -> None:
        receive, send = self._ctx.Pipe(duplex=False)
        _grow_pipe(send)
        path = os.path.join(self._dir, f"worker-{w.index}.http")
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        w.ready = asyncio.Event()
        w.port = None
        w.process = self._ctx.Process(
            target=_worker_main,
            # the port's socket goes along (its descriptor passed at the spawn): the
            # dispatcher's, for the worker to see its backlog (only this process reads from
            # it), or the worker's own share of the port, which the worker reads
            args=(
                w.index,
                self.build,
                self._worker_config(),
                path,
                send,
                self._sock,
                None if self._steered is None else self._steered[w.index],
            ),
            name=f"cranesense-worker-{w.index}",
            # not daemonic: a fused worker starts its own retraining process, which a daemon
            # may not; a worker whose parent is gone exits by itself (see _worker_main)
            daemon=False,
        )
        w.process.start()
        send.close()  # the parent keeps only the reading end: EOF when the worker is gone
        w.reader = threading.Thread(
            target=self._read, args=(w, receive), name=f"worker-{w.index}-rows", daemon=True
        )
        w.reader.start()
        self._loop.add_reader(w.process.sentinel, self._died, w)

    def _worker_config(self) -> ServiceConfig:
        dispatcher = self._out.getsockname()[:2] if self._out is not None else None
        return replace(self.config, dispatcher=dispatcher)

    def _read(self, w: _Worker, conn: Connection) -> None:
        """Commit a worker's rows as they come (a thread per worker: a pickled batch can be
        larger than the pipe holds, and ``recv`` would block the event loop)."""
        store = self.store
        # a writer in its own process takes the worker's bytes as they are
        forward = getattr(store, "add_pickled", None)
        try:
            while True:
                data = conn.recv_bytes()
                kind = data[:1]
                if forward is not None and kind in _FORWARDED:
                    forward(memoryview(data)[1:])
                    continue
                table, rows = read_message(data)
                if table == "samples":
                    store.add_samples(rows)
                elif table == "verdicts":
                    store.add_verdicts(rows)
                elif table == "events":
                    for row in rows:
                        store.add_event(row)
                elif table == "cranes":
                    self._loop.call_soon_threadsafe(self._new_cranes, w, rows)
                elif table == "ready":
                    self._loop.call_soon_threadsafe(self._ready, w, rows)
        except (EOFError, OSError):
            pass  # the worker is gone; a message cut short by its death was never committed
        finally:
            conn.close()

    def _ready(self, w: _Worker, port: int) -> None:
        if w.process.exitcode is not None:  # it died since it said so
            return
        w.port = port
        w.alive = True
        w.ever_ready = True
        w.ready.set()
        if w.restarts:
            self.store.add_event(
                EventRow(time.time(), None, "worker_restarted", {"worker": w.index})
            )

    def _died(self, w: _Worker) -> None:
        """A worker exited: show its cranes UNKNOWN at once and start another."""
        self._loop.remove_reader(w.process.sentinel)
        w.alive = False
        w.port = None
        w.died = time.monotonic()
        code = w.process.exitcode
        for key, value in w.metrics.items():  # its counters so far stay in the totals
            if key[0].endswith(COUNTER_SUFFIXES):
                self.retired[key] += value
        w.metrics = {}
        w.health = {}  # the new process's, once it answers; the old one's must not be summed
        wall = time.time()
        w.down_reason = f"worker {w.index} stopped (exit {code}); restarting"
        w.cards = {}
        self._show_down(w, w.cranes, wall)
        self.store.add_event(
            EventRow(wall, None, "worker_lost", {"worker": w.index, "exitcode": code})
        )
        if self._stopping or not self._serving:
            return
        w.restarts += 1
        # one that died before it was ready (its model cannot load?) is not respawned in a
        # tight loop
        delay = 0.0 if w.ever_ready else 1.0
        self._loop.call_later(delay, self._respawn, w)

    def _show_down(self, w: _Worker, cranes: set[int], wall: float) -> None:
        """Cards and stored verdicts UNKNOWN (at ``wall``) for ``cranes`` of a dead worker."""
        if not cranes:
            return
        reason = w.down_reason
        w.cards.update({cid: _unknown(cid, reason, "worker_down") for cid in cranes})
        self.store.add_verdicts(
            [
                VerdictRow(cid, wall, Verdict.UNKNOWN.value, ("stale",), 0, {}, (reason,))
                for cid in sorted(cranes)
            ]
        )

    def _new_cranes(self, w: _Worker, cranes: list[int]) -> None:
        """A worker's cranes that sent their first rows; read after its death (its last rows
        come out of the pipe after the death is seen), they are shown UNKNOWN too."""
        new = set(cranes) - w.cranes
        w.cranes |= new
        if not w.alive and w.died is not None:
            self._show_down(w, new, time.time())

    def _respawn(self, w: _Worker) -> None:
        if not self._stopping:
            self._spawn(w)

    # -- receiving ------------------------------------------------------------------------

    def _drain(self) -> None:
        recvmsg = self._sock.recvmsg  # type: ignore[union-attr]
        send = self._out.sendto  # type: ignore[union-attr]
        pack = FORWARD_STAMP.pack
        stamped = self._stamped
        workers = self.workers
        n = len(workers)
        woke = time.time()
        for _ in range(DRAIN):
            try:
                data, ancillary, _, _ = recvmsg(
                    proto.MAX_DATAGRAM + 1, ANCILLARY_SIZE if stamped else 0
                )
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if len(data) < proto.HEADER_SIZE:
                self.dropped["short"] += 1
                continue
            w = workers[pick_worker(int.from_bytes(data[CRANE_ID], "little"), n)]
            if w.port is None:
                self.dropped["worker_down"] += 1
                continue
            # the arrival at the port goes along: the worker times the datagram from it
            stamp = arrival_time(ancillary) if stamped else None
            try:
                send(pack(woke if stamp is None else stamp) + data, ("127.0.0.1", w.port))
            except (BlockingIOError, InterruptedError):
                self.dropped["worker_busy"] += 1
            except OSError:
                self.dropped["worker_down"] += 1

    def _socket_full(self) -> int | None:
        """Datagrams the kernel dropped at the port's sockets, every share or the
        dispatcher's (counted since they were bound, at start); None where it cannot tell."""
        socks = self._steered if self._steered is not None else [self._sock]
        counts = [receive_drops(s) for s in socks if s is not None and s.fileno() >= 0]
        known = [c for c in counts if c is not None]
        return sum(known) if known else None

    def _dropped(self, live: list[dict]) -> dict[str, int]:
        """``/health``'s drops: the pool's own by reason, and the kernel's at every socket
        (this process's, the workers' own, the retired ones'; left out where none can tell)."""
        parts = [self._socket_full()]
        if SOCKET_FULL in self.retired:
            parts.append(int(self.retired[SOCKET_FULL]))
        parts += [h["dropped"].get("socket_full") for h in live if "dropped" in h]
        known = [p for p in parts if p is not None]
        return {**self.dropped, **({"socket_full": sum(known)} if known else {})}

    # -- the workers' state ---------------------------------------------------------------

    def _session(self, w: _Worker) -> aiohttp.ClientSession:
        client = self._client.get(w.index)
        path = os.path.join(self._dir, f"worker-{w.index}.http")
        if client is None or client.connector is None or client.connector.path != path:
            client = self._client[w.index] = aiohttp.ClientSession(
                connector=aiohttp.UnixConnector(path=path),
                timeout=aiohttp.ClientTimeout(total=2.0),
            )
        return client

    async def _get(self, w: _Worker, what: str) -> Any:
        async with self._session(w).get(f"http://worker{what}") as r:
            r.raise_for_status()
            return await (r.text() if what == "/metrics" else r.json())

    async def _refresh(self, w: _Worker, what: str = "/snapshot") -> None:
        if not w.alive:
            return
        try:
            body = await self._get(w, what)
        except (aiohttp.ClientError, OSError, TimeoutError):
            return
        if not w.alive:  # it died while we asked: its cards say so already
            return
        if what == "/snapshot":
            cards = {c["crane_id"]: c for c in body["cranes"]}
            w.cranes.update(cards)
            for cid in w.cranes - cards.keys():  # known before a restart, no data since
                cards[cid] = _unknown(cid, f"worker {w.index} restarted; no data since", "stale")
            w.cards = cards
        elif what == "/metrics":
            w.metrics = _parse_metrics(body)
        else:
            w.health = body

    async def _poll_workers(self) -> None:
        # each refresh costs a worker a JSON document of all its cranes, built on its verdict
        # path (1.5 ms at 65 cranes): only while someone looks (the crane ids themselves come
        # with the rows, and /cranes asks afresh)
        k = 0
        every_second = round(1.0 / POLL)
        while True:
            await asyncio.sleep(POLL)
            k += 1
            watched = time.monotonic() - self._watched < WATCHED
            jobs = [self._refresh(w) for w in self.workers] if watched else []
            if k % every_second == 0:  # counters once a second, so a dead worker's are kept
                jobs += [self._refresh(w, "/metrics") for w in self.workers]
            await asyncio.gather(*jobs)

    async def refresh(self) -> None:
        """Every worker's cards, asked now (a view that opens)."""
        await asyncio.gather(*(self._refresh(w) for w in self.workers))

    def snapshot(self) -> dict:
        """Every crane's latest verdict and measured channels, over all workers."""
        self._watched = time.monotonic()
        cards = [c for w in self.workers for c in w.cards.values()]
        cards.sort(key=lambda c: c["crane_id"])
        return {"time": time.time(), "limits": self.limits, "cranes": cards}

    # -- HTTP -----------------------------------------------------------------------------

    def add_routes(self, hook: Callable[[web.Application], None]) -> None:
        """Let another part (the live page, tokens) add to the HTTP app before start."""
        self._route_hooks.append(hook)

    def _app(self) -> web.Application:
        app = web.Application()
        for hook in self._route_hooks:
            hook(app)
        app.router.add_get("/health", self._health)
        app.router.add_get("/cranes", self._cranes)
        app.router.add_get("/cranes/{crane_id}", self._crane)
        app.router.add_get("/metrics", self._metrics)
        return app

    async def _fresh(self) -> list[dict]:
        await self.refresh()
        cards = []
        for c in self.snapshot()["cranes"]:
            card = dict(c)
            card.pop("measured", None)
            cards.append(card)
        return cards

    async def _cranes(self, request: web.Request) -> web.Response:
        return web.json_response(await self._fresh(), dumps=_dumps)

    async def _crane(self, request: web.Request) -> web.Response:
        try:
            cid = int(request.match_info["crane_id"])
        except ValueError:
            raise web.HTTPBadRequest(text="crane id must be an integer") from None
        for card in await self._fresh():
            if card["crane_id"] == cid:
                return web.json_response(card, dumps=_dumps)
        raise web.HTTPNotFound(text=f"no crane {cid}")

    async def _health(self, request: web.Request) -> web.Response:
        await asyncio.gather(*(self._refresh(w, "/health") for w in self.workers))
        live = [w.health for w in self.workers if w.alive and w.health]
        # since the start, as /metrics: a restarted worker's earlier counts are the retired
        # ones (as of the last once-a-second poll before it died)
        rejected: dict[str, int] = defaultdict(int)
        for (name, labels), value in self.retired.items():
            if name == REJECTED:
                rejected[dict(labels).get("reason", "")] += int(value)
        for h in live:
            for k, v in h.get("rejected", {}).items():
                rejected[k] += v
        return web.json_response(
            {
                "status": "ok" if all(w.alive for w in self.workers) else "degraded",
                "steering": self.steering,
                "uptime": time.monotonic() - self._started,
                "sessions": sum(len(w.cranes) for w in self.workers),
                "model_version": self.model_version,
                "samples_committed": self.store.committed["samples"],
                "accepted": int(self.retired.get(ACCEPTED, 0))
                + sum(h.get("accepted", 0) for h in live),
                "rejected": dict(rejected),
                "dropped": self._dropped(live),
                "workers": [
                    {
                        "index": w.index,
                        "pid": w.process.pid if w.process is not None else None,
                        "alive": w.alive,
                        "restarts": w.restarts,
                        "cranes": sorted(w.cranes),
                        "latency": w.health.get("latency") if w.alive else None,
                    }
                    for w in self.workers
                ],
            },
            dumps=_dumps,
        )

    async def _metrics(self, request: web.Request) -> web.Response:
        await asyncio.gather(*(self._refresh(w, "/metrics") for w in self.workers))
        total: dict[tuple, float] = defaultdict(float, self.retired)
        for w in self.workers:
            if not w.alive:
                continue
            for key, value in w.metrics.items():
                total[key] += value
        # the store's own figures, not the workers' hand-over counts
        for key in [k for k in total if k[0] == "cranesense_samples_committed"]:
            del total[key]
        total[("cranesense_samples_committed", ())] = self.store.committed["samples"]
        total[("cranesense_workers_alive", ())] = sum(w.alive for w in self.workers)
        total[("cranesense_worker_restarts_total", ())] = sum(w.restarts for w in self.workers)
        for reason in ("worker_down", "worker_busy", "short"):
            total[("cranesense_datagrams_dropped_total", (("reason", reason),))] = self.dropped[
                reason
            ]
        # the port's sockets are this process's; a worker's own socket (behind a dispatcher)
        # is in its figures, and a dead one's in the retired totals
        own = self._socket_full()
        if own is not None:
            total[SOCKET_FULL] += own
        lines = []
        for (name, labels), value in sorted(total.items()):
            label = ",".join(f'{k}="{v}"' for k, v in labels)
            lines.append(f"{name}{{{label}}} {value!r}" if label else f"{name} {value!r}")
        lines += _store_lines(self.store)
        return web.Response(
            text="\n".join(lines) + "\n", content_type="text/plain", charset="utf-8"
        )


def _store_lines(store: Any) -> list[str]:
    """The store's spool and connection figures, as the one-process service shows them."""
    out = [f"cranesense_store_spooled_rows {float(getattr(store, 'spooled', 0))!r}"]
    for table, n in getattr(store, "dropped", {}).items():
        out.append(f'cranesense_store_dropped_rows_total{{table="{table}"}} {float(n)!r}')
    out.append(f"cranesense_store_connected {float(getattr(store, 'connected', True))!r}")
    return out


def _parse_metrics(text: str) -> dict[tuple, float]:
    """A worker's ``/metrics`` as ``{(sample name, labels): value}``."""
    out: dict[tuple, float] = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            if s.name.endswith("_created"):  # a per-process time, not a count to add up
                continue
            labels = tuple(sorted(s.labels.items()))
            out[(s.name, labels)] = out.get((s.name, labels), 0.0) + float(s.value)
    return out


def _unknown(cid: int, reason: str, criterion: str) -> dict:
    """The card of a crane no worker is judging now."""
    return {
        "crane_id": cid,
        "verdict": Verdict.UNKNOWN.value,
        "criteria": [criterion],
        "reasons": [reason],
        "indicators": {},
        "data_age": math.inf,
        "measured": {},
    }


def pick_worker(crane_id: int, workers: int) -> int:
    """The worker a crane's datagrams go to."""
    return crane_id % workers
