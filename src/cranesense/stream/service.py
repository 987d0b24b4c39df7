"""The real-time service: UDP in, one session per crane, batched model steps, verdicts out.

Per datagram: decode and check (:mod:`cranesense.stream.protocol`), admit its sequence number,
store it, hold its values. A crane whose model step is due (its sensor time has reached the next
step of its model clock: :meth:`~cranesense.stream.session.Session.step_due`; cranes take the
clock's phases in turn, so aligned cranes fall due on different samples) joins the next batch; the
batch runs on the next turn of the event loop, or, under load, ``batch_interval`` after the last
one began, so that the cranes due meanwhile share one model call (the verdict then follows the
datagram by at most that interval plus the processing). When the loop was held up, a batch judges
every step that came due meanwhile, in order, each on the values held at its own time. A crane with
no valid sample for ``stale_periods`` sample periods (counted to the newest arrival read while
datagrams wait in the socket) is reported UNKNOWN, never SAFE, and so is one whose data or model
failed. Beside the Table 3 criteria on the model's estimate, each step judges the storm criteria on
the values received (:class:`~cranesense.safety.storm_batch.StormJudge`: runaway, brake margins,
the wind limit, buffer impacts, measured lift-off and model disagreement); the worst verdict wins,
and the verdict is never SAFE while the advisor recommends stopping. Times in s.
"""

from __future__ import annotations

import asyncio
import bisect
import itertools
import logging
import math
import operator
import socket
import struct
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from aiohttp import web
from prometheus_client import CollectorRegistry, Gauge, generate_latest
from prometheus_client import Counter as PromCounter
from prometheus_client.core import CounterMetricFamily, HistogramMetricFamily
from prometheus_client.registry import Collector

from cranesense.fusion import Estimator, NominalLoads
from cranesense.fusion.bank import Fused, FusionBank
from cranesense.fusion.plant import Sample as FusionSample
from cranesense.interfaces import VerdictSink
from cranesense.safety import Verdict
from cranesense.safety.batch import assess_batch
from cranesense.safety.storm_batch import StormJudge, StormResult
from cranesense.spec import WHEELS, CraneSpec
from cranesense.store.database import EventRow, SampleRow, SQLiteStore, VerdictRow
from cranesense.stream import protocol as proto
from cranesense.stream.portal import CORNER_CHANNELS, ClearedPortal, PortalJudge, PortalResult
from cranesense.stream.session import Session, step_phase
from cranesense.stream.sockets import (
    ANCILLARY_SIZE,
    arrival_time,
    bind_udp,
    receive_drops,
    stamp_arrivals,
)
from cranesense.stream.sockets import dumps as _dumps

Address = tuple[str, int]
ADVICE_VALUES: tuple[str, ...] = ("max_trolley_torque", "max_gantry_torque", "max_speed")


class Advising(Protocol):
    """What the service asks of an operating advisor (see :mod:`cranesense.advisory`)."""

    def update(self, crane_id: int, measured: dict, now: float) -> object: ...

    def advice(self, crane_id: int) -> object | None: ...

    def forget(self, crane_id: int) -> None: ...


NOMINAL_COLUMNS: tuple[str, ...] = tuple(f"nominal_wheel_load_{w}" for w in WHEELS)
STORM_COLUMNS: tuple[str, ...] = ("gust_pre_alarm", "gust_alarm")
"""The in-service gust limits a verdict was judged against [m/s] (stored, not sent)."""
VERDICT_COLUMNS: tuple[str, ...] = (*proto.VERDICT_FIELDS, *STORM_COLUMNS, *NOMINAL_COLUMNS)
"""Value columns of a stored verdict: its indicators, the data age, the storm values and the
nominal loads (a brake margin without wind is stored as infinity)."""
_SEVERITY = {v: v.severity for v in Verdict}
"""A verdict's rank by plain lookup (the property costs a call at every crane's step)."""
DRAIN = 128
"""Datagrams read per wake-up before a batch is judged: bounds the wait of the first one."""
FORWARD_STAMP = struct.Struct("<d")
"""What a dispatcher puts before each datagram it forwards: the arrival at the port [s, Unix
time]."""


@dataclass(frozen=True)
class ServiceConfig:
    """How the service listens and judges.

    Parameters
    ----------
    listen
        UDP address for sensor datagrams (loopback unless told otherwise).
    http
        Address of the HTTP API, or None for none.
    verdict_to
        Where verdict datagrams go, or None.
    key
        Shared HMAC key; with one, untagged or badly tagged datagrams are rejected.
    sample_rate
        Expected sensor rate per crane [Hz], for the stale bound and the model clocks' phases
        (:func:`~cranesense.stream.session.step_phase`).
    stale_periods
        Sample periods without a valid sample after which a crane is UNKNOWN.
    window
        Reorder window in sequence numbers.
    receive_buffer
        Socket receive buffer [bytes]: absorbs bursts while a batch is judged.
    batch_interval
        Shortest time between two model batches [s]. A model call costs about as much for
        one crane as for twenty, so under load the cranes that come due gather for up to
        this long and share one call; a crane alone is judged at once. Under load the
        cranes also gather while a batch is judged, so this is kept short: with 4 ms,
        the bursts of 100-150 cranes that all send in one millisecond waited those 4 ms
        on top of their batch (p99 +4 to +15 ms in benchmarks/bench_service.py).
    adhesion_factor
        The rails' state for the brake margins: it multiplies the wheel-rail adhesion of the
        crane spec (1 dry rail, the default; about 0.55 wet). Within (0, 1].
    http_ssl
        TLS context of the HTTP API (an ``ssl.SSLContext``), or None for plain HTTP.
    http_path
        A UNIX socket path for the HTTP API instead of ``http`` (a worker of
        :mod:`cranesense.stream.workers` answers its parent there, in a private folder).
    dispatcher
        A worker's dispatcher: datagrams are taken only from this address, each behind the
        arrival stamp the dispatcher read at the port (:data:`FORWARD_STAMP`), so that the
        time one waited in the dispatcher counts in its latency and its crane's silence.
    """

    listen: Address = ("127.0.0.1", 47800)
    http: Address | None = ("127.0.0.1", 8080)
    verdict_to: Address | None = None
    key: bytes | None = None
    sample_rate: float = 100.0
    stale_periods: float = 3.0
    window: int = 64
    receive_buffer: int = 8 << 20
    batch_interval: float = 0.001
    adhesion_factor: float = 1.0
    http_ssl: object | None = None
    http_path: str | None = None
    dispatcher: Address | None = None

    def __post_init__(self) -> None:
        if not 0.0 < self.adhesion_factor <= 1.0:
            raise ValueError(f"adhesion factor must be within (0, 1], got {self.adhesion_factor}")

    @property
    def stale_after(self) -> float:
        return self.stale_periods / self.sample_rate


log = logging.getLogger(__name__)

RETRAINER_START = 30.0
"""Longest wait at start for the fusion's retraining worker to finish starting [s]."""

LATENCY_BUCKETS: tuple[float, ...] = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.5)
"""Upper bounds of the latency histogram's buckets [s]."""


class _Counts:
    """What the hot path counts, in plain numbers; Prometheus reads them when scraped."""

    def __init__(self) -> None:
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.verdicts: Counter[str] = Counter()
        self.criteria: Counter[str] = Counter()
        self.latency = [0] * (len(LATENCY_BUCKETS) + 1)  # the last: beyond every bound
        self.latency_sum = 0.0
        self.socket_full: Callable[[], int | None] = lambda: None  # read from the kernel

    def observe(self, latency: float) -> None:
        self.latency[bisect.bisect_left(LATENCY_BUCKETS, latency)] += 1
        self.latency_sum += latency


class _CountsCollector(Collector):
    def __init__(self, counts: _Counts) -> None:
        self.counts = counts

    def collect(self):
        c = self.counts
        yield CounterMetricFamily("cranesense_datagrams_accepted", "Valid samples", c.accepted)
        rejected = CounterMetricFamily(
            "cranesense_datagrams_rejected", "Rejected datagrams", labels=["reason"]
        )
        for reason, n in sorted(c.rejected.items()):
            rejected.add_metric([reason], n)
        yield rejected
        full = c.socket_full()
        if full is not None:
            dropped = CounterMetricFamily(
                "cranesense_datagrams_dropped",
                "Datagrams lost before they were read",
                labels=["reason"],
            )
            dropped.add_metric(["socket_full"], full)
            yield dropped
        verdicts = CounterMetricFamily("cranesense_verdicts", "Verdicts issued", labels=["verdict"])
        for v in Verdict:
            verdicts.add_metric([v.value], c.verdicts[v.value])
        yield verdicts
        criteria = CounterMetricFamily(
            "cranesense_criteria", "Verdicts in which a criterion fired", labels=["criterion"]
        )
        for name in proto.CRITERIA:
            criteria.add_metric([name], c.criteria[name])
        yield criteria
        cumulative = list(itertools.accumulate(c.latency))
        latency = HistogramMetricFamily(
            "cranesense_verdict_latency_seconds", "Receipt of a sample to its verdict"
        )
        latency.add_metric(
            [],
            [(repr(b), n) for b, n in zip(LATENCY_BUCKETS, cumulative, strict=False)]
            + [("+Inf", cumulative[-1])],
            c.latency_sum,
        )
        yield latency


class _Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        # per-datagram and per-verdict counts cost a lock each in prometheus_client: the hot
        # path adds to plain numbers instead, read at scrape time
        self.counts = _Counts()
        r.register(_CountsCollector(self.counts))
        self.sessions = Gauge("cranesense_sessions", "Cranes with a session", registry=r)
        self.swaps = PromCounter("cranesense_model_swaps", "Model replacements", registry=r)
        self.committed = Gauge(
            "cranesense_samples_committed", "Samples committed to the store", registry=r
        )


class CraneService:
    """The service; ``await start()``, then ``await stop()`` (or run :func:`serve`).

    With a :class:`~cranesense.fusion.bank.FusionBank` as the estimator every crane runs the
    data-model fusion loop: all its readings are filtered, the wheel loads are the fused
    estimate, drift, retraining and model swaps are stored as events, and a sensor the model
    needs that is dead or stuck makes the verdict UNKNOWN.

    Attributes
    ----------
    upstream
        A worker's view of the dispatcher's socket (set by :mod:`cranesense.stream.workers`),
        only peeked at: datagrams waiting there mean the service is behind, not its cranes
        silent. None in one process.
    port_socket
        A UDP socket already bound to take the datagrams from, instead of binding
        ``config.listen`` at start (a worker's share of the port, set by
        :mod:`cranesense.stream.workers`); None in one process.
    """

    def __init__(
        self,
        estimator: Estimator | FusionBank,
        crane: CraneSpec,
        store: SQLiteStore,
        config: ServiceConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        advisor: Advising | None = None,
    ) -> None:
        self.estimator = estimator
        self.advisor = advisor
        self.crane = crane
        self.store = store
        self.config = config if config is not None else ServiceConfig()
        self.clock = clock
        self.sessions: dict[int, Session] = {}
        self.metrics = _Metrics()
        self._nominal = NominalLoads(crane)
        self.storm = StormJudge(crane, self.config.adhesion_factor)
        self.portal = PortalJudge(crane)
        self._due: dict[int, float] = {}
        self._step: tuple[object, float, float] = (None, math.nan, math.nan)  # model, period, early
        self._scheduled = False
        self._last_batch = -math.inf
        self._batch: asyncio.TimerHandle | asyncio.Handle | None = None
        self._verdict_rows: list[VerdictRow] = []
        self._advice: dict[int, tuple[object, dict, dict[str, float], tuple[str, ...]]] = {}
        self._sock: socket.socket | None = None
        self._stamped = False
        self._last_socket_full: int | None = None
        self._read_until = -math.inf  # the newest arrival read from the socket
        self.upstream: socket.socket | None = None
        self.port_socket: socket.socket | None = None
        self._out: asyncio.DatagramTransport | None = None
        self._http: web.AppRunner | None = None
        self._watch: asyncio.Task | None = None
        self._verdict_seq = 0
        self._latencies: deque[float] = deque(maxlen=100_000)
        self._route_hooks: list[Callable[[web.Application], None]] = []
        self._sinks: list[VerdictSink] = []
        self._started = 0.0
        self.listen_address: Address | None = None
        self.http_address: Address | None = None
        self.stopped = asyncio.Event()

    # -- life cycle -----------------------------------------------------------------------

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._started = self.clock()
        if self.fusing:
            # the shared retraining worker spawns now, not on the verdict path at a drift,
            # and imports before the first datagram is read: started beside a stream, its
            # seconds of imports (on the time the verdicts leave) held verdicts up to 130 ms
            self.estimator.start()
            if not await asyncio.to_thread(self.estimator.wait_ready, RETRAINER_START):
                log.warning(
                    "the retraining worker did not start in %.0f s; serving without waiting",
                    RETRAINER_START,
                )
        sock = self.port_socket
        if sock is None:
            sock = bind_udp(self.config.listen, self.config.receive_buffer)
            # a share of the port is counted by the process that holds it for the run
            self.metrics.counts.socket_full = lambda: self._socket_full(sock)
        self._sock = sock
        self._stamped = stamp_arrivals(sock)
        self.listen_address = sock.getsockname()[:2]
        loop.add_reader(sock.fileno(), self._drain)
        if self.config.verdict_to is not None:
            self._out, _ = await loop.create_datagram_endpoint(
                asyncio.DatagramProtocol, remote_addr=self.config.verdict_to
            )
        if self.config.http_path is not None:
            self._http = web.AppRunner(self._app(), access_log=None, shutdown_timeout=2.0)
            await self._http.setup()
            await web.UnixSite(self._http, self.config.http_path).start()
        elif self.config.http is not None:
            self._http = web.AppRunner(self._app(), access_log=None, shutdown_timeout=2.0)
            await self._http.setup()
            site = web.TCPSite(self._http, *self.config.http, ssl_context=self.config.http_ssl)
            await site.start()
            self.http_address = site._server.sockets[0].getsockname()[:2]  # type: ignore[union-attr]
        for sink in self._sinks:
            await sink.start()
        self._watch = asyncio.create_task(self._watch_stale())
        self.store.add_event(
            EventRow(time.time(), None, "start", {"model": self.estimator.version})
        )

    async def stop(self) -> None:
        """Stop receiving, judge what is pending, and flush the store."""
        if self._sock is not None:
            asyncio.get_running_loop().remove_reader(self._sock.fileno())
            self.metrics.counts.socket_full()  # a last reading: it stays readable after this
            self._sock.close()
            self._sock = None
        if self._watch is not None:
            self._watch.cancel()
        if self._batch is not None:
            self._batch.cancel()
        if self._due:
            self._process()
        for sink in self._sinks:
            await sink.stop()
        if self._http is not None:
            await self._http.cleanup()
        if self._out is not None:
            self._out.close()
        if self.fusing:
            self.estimator.close()
        self.store.add_event(EventRow(time.time(), None, "stop", {}))
        await asyncio.to_thread(self.store.flush)
        self.stopped.set()

    @property
    def accepted(self) -> int:
        """Valid samples taken so far."""
        return self.metrics.counts.accepted

    @property
    def rejections(self) -> Counter[str]:
        """Rejected datagrams so far, by reason."""
        return self.metrics.counts.rejected

    @property
    def dropped(self) -> dict[str, int]:
        """Datagrams lost before they were read, by reason: ``socket_full``, those the kernel
        dropped at the service's socket (empty for a share of the port it was given)."""
        full = self.metrics.counts.socket_full()
        return {} if full is None else {"socket_full": full}

    def _socket_full(self, sock: socket.socket) -> int | None:
        # the count stays readable after stop closed the socket
        if sock.fileno() >= 0:
            self._last_socket_full = receive_drops(sock)
        return self._last_socket_full

    @property
    def fusing(self) -> bool:
        """Whether the cranes run the data-model fusion loop."""
        return isinstance(self.estimator, FusionBank)

    def swap_estimator(self, estimator: Estimator) -> None:
        """Put a new model in service; every crane's recurrent state restarts."""
        old = self.estimator.version
        self.estimator = estimator
        self.metrics.swaps.inc()
        self.store.add_event(
            EventRow(time.time(), None, "model_swap", {"from": old, "to": estimator.version})
        )

    # -- receiving ------------------------------------------------------------------------

    def _drain(self) -> None:
        # read everything waiting (up to a bound) before judging: the due cranes of one
        # wake-up then share one model step, where asyncio's transport reads one datagram
        # per turn of the loop; the batch is decoded in one pass (proto.decode_batch)
        woke = self.clock()
        datagrams: list[bytes] = []
        arrivals: list[float] = []
        sock = self._sock
        stamped = self._stamped
        # each datagram timed from its arrival in the socket (the kernel's stamp), so the
        # time it waited there while a batch was judged counts in its latency; without
        # stamps, from the wake-up (a datagram read later is not younger)
        to_clock = time.time() - woke
        recv, recvmsg = sock.recv, sock.recvmsg  # type: ignore[union-attr]
        if self.config.dispatcher is not None:
            self._read_forwarded(datagrams, arrivals, woke, to_clock)
        else:
            for _ in range(DRAIN):
                try:
                    if stamped:
                        data, ancillary, _, _ = recvmsg(proto.MAX_DATAGRAM + 1, ANCILLARY_SIZE)
                        stamp = arrival_time(ancillary)
                    else:
                        data, stamp = recv(proto.MAX_DATAGRAM + 1), None
                except OSError:  # nothing left (EAGAIN) or the socket closed
                    break
                datagrams.append(data)
                arrivals.append(woke if stamp is None else min(woke, stamp - to_clock))
        if not datagrams:
            return
        self._read_until = max(self._read_until, max(arrivals))
        rows: list[SampleRow] = []
        for msg, received in zip(
            proto.decode_batch(datagrams, self.config.key), arrivals, strict=True
        ):
            row = self._admit(msg, received)
            if row is not None:
                rows.append(row)
        if rows:
            self.store.add_samples(rows)

    def _read_forwarded(
        self, datagrams: list[bytes], arrivals: list[float], woke: float, to_clock: float
    ) -> None:
        """A worker's read: the dispatcher's datagrams, each timed from its stamp."""
        recvfrom = self._sock.recvfrom  # type: ignore[union-attr]
        dispatcher = self.config.dispatcher
        head = FORWARD_STAMP.size
        unpack = FORWARD_STAMP.unpack_from
        for _ in range(DRAIN):
            try:
                data, addr = recvfrom(head + proto.MAX_DATAGRAM + 1)
            except OSError:  # nothing left (EAGAIN) or the socket closed
                break
            if addr[:2] != dispatcher or len(data) < head:
                self._reject("not_from_dispatcher")  # the worker's port is not the plant's
                continue
            datagrams.append(data[head:])
            arrivals.append(min(woke, unpack(data)[0] - to_clock))

    def datagram_received(self, data: bytes, addr: Address) -> None:
        """Take one datagram (the socket reader takes them in batches)."""
        row = self._receive(data)
        if row is not None:
            self.store.add_samples([row])

    def _receive(self, data: bytes) -> SampleRow | None:
        """Check and hold one datagram; its store row if it was accepted."""
        received = self.clock()
        return self._admit(proto.decode(data, self.config.key), received)

    def _admit(self, msg: proto.Message | proto.Rejected, received: float) -> SampleRow | None:
        """Hold one decoded datagram received at ``received``; its store row if accepted."""
        if isinstance(msg, proto.Rejected):
            self._reject(msg.reason.value)
            return None
        if not isinstance(msg, proto.Sample):
            self._reject("unexpected_type")
            return None
        session = self.sessions.get(msg.crane_id)
        if session is None:
            # cranes take their model clocks' phases in turn: aligned cranes fall due apart
            session = self.sessions[msg.crane_id] = Session(
                msg.crane_id,
                self.config.window,
                keep_readings=self.fusing,
                phase=step_phase(
                    len(self.sessions), self.config.sample_rate / self.estimator.sample_rate
                ),
            )
            self.metrics.sessions.set(len(self.sessions))
        why = session.admit(msg.sequence)
        if why is not None:
            self._reject(why)
            return None
        self.metrics.counts.accepted += 1
        row = SampleRow(msg.crane_id, msg.sequence, msg.timestamp, time.time(), msg.values)
        was_stale = session.stale
        if not session.apply(msg.sequence, msg.timestamp, msg.values, received):
            return row
        if was_stale:
            self.store.add_event(EventRow(time.time(), msg.crane_id, "fresh", {}))
        step = self._step
        if step[0] is not self.estimator:  # the model's rate is a chain of properties
            period = 1.0 / self.estimator.sample_rate
            # half a sample early is still this tick's sample (the next is half a sample late)
            early = min(0.5 / self.config.sample_rate, 0.5 * period)
            step = self._step = (self.estimator, period, early)
        _, period, early = step
        if session.clock_set_back(msg.timestamp, period):
            # the model state, the gust means and the advisor's wind run on sensor time: an
            # hour of readings stamped ahead would stay in a 3 s mean for an hour
            self._forget(msg.crane_id)
            self.store.add_event(
                EventRow(
                    time.time(),
                    msg.crane_id,
                    "clock_set_back",
                    {"last_step": session.last_step, "sensor_time": msg.timestamp},
                )
            )
        if session.step_due(msg.timestamp, period, early):
            self._due.setdefault(msg.crane_id, received)
            if not self._scheduled:
                self._scheduled = True
                loop = asyncio.get_running_loop()
                interval = self.config.batch_interval
                wait = min(interval, self._last_batch + interval - received)
                if wait > 0:
                    self._batch = loop.call_later(wait, self._process)
                else:
                    self._batch = loop.call_soon(self._process)
        return row

    def _reject(self, reason: str) -> None:
        self.metrics.counts.rejected[reason] += 1

    # -- judging --------------------------------------------------------------------------

    def _process(self) -> None:
        self._scheduled = False
        self._last_batch = self.clock()
        due, self._due = self._due, {}
        # a late batch (the loop was held up) finds several steps due for a crane: each is
        # judged, in order, so the model keeps to its own clock and no step's verdict is lost
        steps = {cid: self.sessions[cid].take_steps() for cid in due}
        for cid, queued in steps.items():
            if not queued:
                s = self.sessions[cid]
                queued.append((s.sensor_time, dict(s.values)))
        for r in range(max((len(v) for v in steps.values()), default=0)):
            self._judge({cid: v[r] for cid, v in steps.items() if len(v) > r}, due)
        self._store_verdicts()

    def _judge(self, steps: dict[int, tuple[float, dict[str, float]]], due: dict[int, float]):
        """One model step for each crane of ``steps`` (sensor time, values then), and verdicts."""
        features = self.estimator.features
        needed = frozenset(features)
        pick = operator.itemgetter(*features) if len(features) > 1 else _one(features[0])
        ready: list[int] = []
        rows: list[tuple[float, ...]] = []
        for cid, (_, values) in steps.items():
            if not needed.issubset(values):
                missing = [f for f in features if f not in values]
                if self.fusing:  # the loop starts once every input has been read
                    self.sessions[cid].take_readings(steps[cid][0])
                self._emit(
                    cid,
                    Verdict.UNKNOWN,
                    ("invalid_data",),
                    [f"channel {missing[0]} never received"],
                    {},
                    due[cid],
                )
                continue
            ready.append(cid)
            rows.append(pick(values))
        if not ready:
            return
        beam = self.crane.hoist.lifting_beam_mass
        masses = [steps[c][1].get("payload_mass", beam) for c in ready]
        fused: list[Fused] | None = None
        try:
            if self.fusing:
                samples = [
                    FusionSample(steps[c][0], self.sessions[c].take_readings(steps[c][0]), m)
                    for c, m in zip(ready, masses, strict=True)
                ]
                fused = self.estimator.fuse(ready, samples)
                y = np.array([f.outputs for f in fused])
            else:
                y = np.asarray(self.estimator.step(ready, np.asarray(rows, dtype=np.float32)))
            failed = None if y.shape == (len(ready), len(self.estimator.outputs)) else "shape"
        except Exception as exc:  # a failed model must give UNKNOWN, not stop the service
            y, failed = None, f"{type(exc).__name__}: {exc}"
        if failed is not None:
            for cid in ready:
                self._emit(
                    cid,
                    Verdict.UNKNOWN,
                    ("model_failed",),
                    [f"model failed ({failed})"],
                    {},
                    due[cid],
                )
            return
        col = {name: k for k, name in enumerate(self.estimator.outputs)}
        loads = y[:, [col[f"wheel_load_{w}"] for w in WHEELS]]
        # the cranes of a batch mostly carry the same load: each mass's nominal loads once
        per_mass: dict[float, tuple[dict[str, float], list[float], dict[str, float]]] = {}
        for m in masses:
            if m not in per_mass:
                n = self._nominal(m)
                per_mass[m] = (
                    n,
                    [n[w] for w in WHEELS],
                    {k: n[w] for k, w in zip(NOMINAL_COLUMNS, WHEELS, strict=True)},
                )
        nominals = [per_mass[m] for m in masses]
        n0 = np.array([n[1] for n in nominals])
        judged = assess_batch(
            loads, y[:, col["lateral_offset"]], y[:, col["vertical_lift"]], n0, self.crane.safety
        )
        # the advice first: the verdict is never SAFE while the advisor says stop
        advised = [self._advise(cid, self.sessions[cid]) for cid in ready]
        self.storm.horizon = 1.0 / self.estimator.sample_rate
        held = [steps[c][1] for c in ready]
        if fused is not None:  # a sensor the loop finds dead or stuck is not judged on
            held = [_without_broken(v, f.estimate.flags) for v, f in zip(held, fused, strict=True)]
        storms = self.storm.judge(
            ready,
            [steps[c][0] for c in ready],
            held,
            loads,
            masses,
            n0,
            [bool(a[0] and a[0].get("stop_recommended")) for a in advised],
        )
        finite = np.isfinite(y).all(axis=1).tolist()
        portals = self.portal.judge_batch(held, masses)
        # a model's corner loads are not the measured ones the portal judges and stores under
        # these names: a crane without load cells gets none rather than an estimate as a reading
        shown = [k for k, name in enumerate(self.estimator.outputs) if name not in CORNER_CHANNELS]
        outputs = [self.estimator.outputs[k] for k in shown]
        shown_y = y[:, shown] if len(shown) < y.shape[1] else y
        for i, (cid, row) in enumerate(zip(ready, shown_y.tolist(), strict=True)):
            verdict, criteria, reasons = judged[i]
            if not finite[i]:
                verdict, criteria = Verdict.UNKNOWN, ("model_failed",)
                reasons = ["model failed (non-finite output)"]
            out = dict(zip(outputs, row, strict=True))
            if fused is not None:
                verdict, criteria, reasons = self._fusion_verdict(
                    cid, fused[i], verdict, criteria, list(reasons)
                )
            st = storms[i]
            out.update(st.indicators)
            if st.criteria:
                verdict = max(verdict, st.verdict, key=_SEVERITY.__getitem__)
                criteria = tuple(dict.fromkeys((*criteria, *st.criteria)))
                reasons = [*reasons, *st.messages]
            pt = portals[i]
            if pt is not None:
                verdict, criteria, reasons = _with_portal(pt, out, verdict, criteria, reasons)
            nominal, _, columns = nominals[i]
            self._emit(
                cid, verdict, criteria, reasons, out, due[cid], nominal, columns, advised[i], st, pt
            )

    def _fusion_verdict(
        self,
        cid: int,
        f: Fused,
        verdict: Verdict,
        criteria: tuple[str, ...],
        reasons: list[str],
    ) -> tuple[Verdict, tuple[str, ...], list[str]]:
        """Fold one crane's fusion state into its verdict; store the loop's events."""
        session = self.sessions[cid]
        session.model_version = (self.estimator.version + f.model_version - 1) & 0xFFFF
        now = time.time()
        for e in f.events:
            self.store.add_event(
                EventRow(now, cid, e.kind, {"message": e.message, "sensor_time": e.time})
            )
            if e.kind == "swapped":
                self.metrics.swaps.inc()
        est = f.estimate
        session.fusion = f  # made JSON when read (_current), not at every step
        inputs = set(self.estimator.features)
        broken = [
            fl for fl in est.flags if fl.split(":")[0] in inputs and fl.endswith(("dead", "stuck"))
        ]
        if broken:
            return (
                Verdict.UNKNOWN,
                ("invalid_data",),
                [f"sensor {fl} (a model input)" for fl in broken],
            )
        if est.flags:
            reasons.append(f"degraded: {', '.join(est.flags)}")
        if f.drift_detected:
            reasons.append(f"model drift: window error {est.window_error:.3f}")
        return verdict, criteria, reasons

    def _emit(
        self,
        cid: int,
        verdict: Verdict,
        criteria: tuple[str, ...],
        reasons: list[str],
        indicators: dict[str, float],
        received: float,
        nominal: dict[str, float] | None = None,
        nominal_columns: dict[str, float] | None = None,
        advised: tuple[dict | None, dict[str, float], tuple[str, ...]] | None = None,
        storm: StormResult | None = None,
        portal: PortalResult | None = None,
    ) -> None:
        now = self.clock()
        wall = time.time()
        session = self.sessions[cid]
        age = max(0.0, now - session.received) if math.isfinite(session.received) else math.inf
        version = self._model_version(session)
        advice, advised_values, flags = (
            advised if advised is not None else self._advise(cid, session)
        )
        name = verdict.value  # an enum's value is a Python-level property: read it once
        session.verdict = {
            "crane_id": cid,
            "verdict": name,
            "criteria": list(criteria),
            "reasons": reasons,
            "indicators": indicators,
            "nominal_wheel_load": nominal or {},
            "model_version": version,
            "data_age": age,
            "sensor_time": session.sensor_time,
            "issued": wall,
            "advice": advice,
        }
        if storm is not None:  # made JSON when read (_current), not at every step
            session.verdict["storm"] = storm
        if portal is not None:
            session.verdict["portal"] = portal.portal
        if session.fusion is not None:
            session.verdict["fusion"] = session.fusion
        for sink in self._sinks:
            sink.offer(cid, session.verdict)  # notes it; the sink publishes at its own rate
        counts = self.metrics.counts
        counts.verdicts[name] += 1
        for c in criteria:
            counts.criteria[c] += 1
        if math.isfinite(received):
            counts.observe(now - received)
            self._latencies.append(now - received)
        values = {**indicators, **advised_values, "data_age": age, **(nominal_columns or {})}
        # stored with the batch (one queue hand-over for all its cranes)
        self._verdict_rows.append(VerdictRow(cid, wall, name, criteria, version, values, reasons))
        if self._out is not None:
            shown = {**indicators, **advised_values, "data_age": age}
            self._verdict_seq += 1
            msg = proto.VerdictMessage(
                cid,
                self._verdict_seq,
                wall,
                proto.Verdict[name],
                tuple(c for c in criteria if c in proto.CRITERIA),
                version,
                shown,
                flags,
            )
            self._out.sendto(proto.encode_verdict(msg, self.config.key))

    def _store_verdicts(self) -> None:
        """Queue the verdicts issued since the last call for the store."""
        if self._verdict_rows:
            rows, self._verdict_rows = self._verdict_rows, []
            self.store.add_verdicts(rows)

    def _model_version(self, session: Session) -> int:
        """The number of the model judging a crane (a fused crane's changes on each swap)."""
        v = session.model_version
        return self.estimator.version if v is None else v

    def _advise(
        self, cid: int, session: Session
    ) -> tuple[dict | None, dict[str, float], tuple[str, ...]]:
        """A crane's latest advice, refreshed from its held values: its JSON, its values for
        the verdict and its flags (worked out once per new advice, not per verdict)."""
        if self.advisor is None:
            return None, {}, ()
        try:
            if not session.stale and session.values:
                # sensor time, so the wind alarm's delays replay the same way
                self.advisor.update(cid, session.values, session.sensor_time)
            advice = self.advisor.advice(cid)
        except Exception as exc:  # advice must never stop the verdicts
            self.store.add_event(EventRow(time.time(), cid, "advice_failed", {"error": str(exc)}))
            return None, {}, ()
        if advice is None:
            return None, {}, ()
        held = self._advice.get(cid)
        if held is None or held[0] is not advice:
            js = advice.to_json()
            values = {k: math.nan if js[k] is None else float(js[k]) for k in ADVICE_VALUES}
            held = self._advice[cid] = (advice, js, values, _advice_flags(js))
        return held[1], held[2], held[3]

    async def _watch_stale(self) -> None:
        limit = self.config.stale_after
        tick = min(0.01, limit / 3)
        while True:
            await asyncio.sleep(tick)
            now = self.clock()
            self.metrics.committed.set(self.store.committed["samples"])
            # while datagrams wait in the socket (the service is behind), a crane's silence is
            # measured to the newest arrival read: what it sent meanwhile waits there too, and
            # the service's own lag shows in the verdicts' latency and data age instead
            heard = self._read_until if self._socket_holds_data() else now
            for cid, session in self.sessions.items():
                if not session.stale and heard - session.received > limit:
                    session.stale = True
                    self._forget(cid)
                    age = session.age(now)
                    self._emit(
                        cid,
                        Verdict.UNKNOWN,
                        ("stale",),
                        [f"no valid sample for {age:.3f} s (limit {limit:.3f} s)"],
                        {},
                        math.nan,
                    )
                    self.store.add_event(EventRow(time.time(), cid, "stale", {"age": age}))
            self._store_verdicts()

    def _forget(self, cid: int) -> None:
        """Start a crane's model state, storm criteria and advice over (its stream restarts)."""
        self.estimator.forget(cid)
        self.storm.forget(cid)
        if self.advisor is not None:
            self.advisor.forget(cid)
            self._advice.pop(cid, None)

    def _socket_holds_data(self) -> bool:
        """Whether a datagram waits unread in the service's socket or, for a worker, in the
        dispatcher's (:attr:`upstream`): either way the service is behind its cranes."""
        return any(_holds_data(s) for s in (self._sock, self.upstream) if s is not None)

    # -- HTTP -----------------------------------------------------------------------------

    def add_sink(self, sink: VerdictSink) -> None:
        """Hand every verdict to a publisher (OPC UA, Sparkplug); started and stopped with
        the service."""
        self._sinks.append(sink)

    def add_routes(self, hook: Callable[[web.Application], None]) -> None:
        """Let another part (the live page) add its routes to the HTTP app before start."""
        self._route_hooks.append(hook)

    def snapshot(self) -> dict:
        """Every crane's current verdict and measured channels, for pages and tools."""
        now = time.time()
        cranes = []
        for _, session in sorted(self.sessions.items()):
            card = self._current(session)
            card["measured"] = dict(session.values)
            cranes.append(card)
        return {"time": now, "limits": self.crane.safety.model_dump(), "cranes": cranes}

    def _app(self) -> web.Application:
        app = web.Application()
        for hook in self._route_hooks:
            hook(app)
        app.router.add_get("/health", self._health)
        app.router.add_get("/cranes", self._cranes)
        app.router.add_get("/cranes/{crane_id}", self._crane)
        app.router.add_get("/metrics", self._metrics)
        return app

    def _current(self, session: Session) -> dict:
        v = (
            dict(session.verdict)
            if session.verdict
            else {
                "crane_id": session.crane_id,
                "verdict": Verdict.UNKNOWN.value,
                "criteria": [],
                "reasons": ["no verdict yet"],
                "indicators": {},
                "model_version": self._model_version(session),
            }
        )
        v["data_age"] = session.age(self.clock())
        if isinstance(v.get("storm"), StormResult):
            v["storm"] = _storm_json(v["storm"])
        if isinstance(v.get("portal"), ClearedPortal):
            v["portal"] = dict(v["portal"])
        if isinstance(v.get("fusion"), Fused):
            v["fusion"] = _fusion_json(v["fusion"])
        return v

    def latency_quantiles(self) -> dict[str, float | None]:
        """Receipt-to-verdict latency over the last 100,000 verdicts [s]."""
        if not self._latencies:
            return {"p50": None, "p99": None, "max": None}
        lat = np.fromiter(self._latencies, float)
        p50, p99 = np.quantile(lat, [0.5, 0.99])
        return {"p50": float(p50), "p99": float(p99), "max": float(lat.max())}

    async def _health(self, request: web.Request) -> web.Response:
        return web.json_response(
            {
                "status": "ok",
                "uptime": self.clock() - self._started,
                "sessions": len(self.sessions),
                "model_version": self.estimator.version,
                "samples_committed": self.store.committed["samples"],
                "accepted": self.accepted,
                "rejected": dict(self.rejections),
                "dropped": self.dropped,
                "latency": self.latency_quantiles(),
            }
        )

    async def _cranes(self, request: web.Request) -> web.Response:
        return web.json_response(
            [self._current(s) for _, s in sorted(self.sessions.items())], dumps=_dumps
        )

    async def _crane(self, request: web.Request) -> web.Response:
        try:
            cid = int(request.match_info["crane_id"])
        except ValueError:
            raise web.HTTPBadRequest(text="crane id must be an integer") from None
        session = self.sessions.get(cid)
        if session is None:
            raise web.HTTPNotFound(text=f"no crane {cid}")
        return web.json_response(self._current(session), dumps=_dumps)

    async def _metrics(self, request: web.Request) -> web.Response:
        self.metrics.committed.set(self.store.committed["samples"])
        return web.Response(
            body=generate_latest(self.metrics.registry), content_type="text/plain", charset="utf-8"
        )


_PEEK = socket.MSG_PEEK | getattr(socket, "MSG_DONTWAIT", 0)


def _holds_data(sock: socket.socket) -> bool:
    """Whether a datagram waits in ``sock``, unread (a peek: nothing is taken)."""
    # MSG_DONTWAIT: a socket shared with another process may be in blocking mode there
    try:
        sock.recv(1, _PEEK)
    except OSError:  # nothing waiting (EAGAIN), or the socket closed; Windows reports a
        return False  # truncated peek as an error: there silence counts to the present
    return True


def _one(name: str) -> Callable[[dict[str, float]], tuple[float]]:
    """A one-channel ``itemgetter`` that still returns a tuple."""
    return lambda values: (values[name],)


def _without_broken(values: dict[str, float], flags: Sequence[str]) -> dict[str, float]:
    """The held values without the channels the fusion loop flags dead or stuck."""
    broken = {fl.split(":")[0] for fl in flags if fl.endswith(("dead", "stuck"))}
    return {k: v for k, v in values.items() if k not in broken} if broken else values


def _with_portal(
    pt: PortalResult,
    out: dict[str, float],
    verdict: Verdict,
    criteria: tuple[str, ...],
    reasons: list[str],
) -> tuple[Verdict, tuple[str, ...], list[str]]:
    """Fold a crane's portal judgement into its verdict; its values into ``out``."""
    out.update(pt.indicators)
    if not pt.criteria:
        return verdict, criteria, reasons
    verdict = max(verdict, pt.verdict, key=_SEVERITY.__getitem__)
    return verdict, tuple(dict.fromkeys((*criteria, *pt.criteria))), [*reasons, *pt.messages]


def _fusion_json(f: Fused) -> dict:
    """A fused crane's loop state for HTTP."""
    est = f.estimate
    return {
        "model_version": f.model_version,
        "window_error": float(est.window_error),
        "drift_detected": f.drift_detected,
        "retraining": f.retraining,
        "flags": list(est.flags),
        "surrogate_wheel_load": dict(zip(WHEELS, map(float, est.surrogate[:4]), strict=True)),
        "physics_wheel_load": dict(zip(WHEELS, map(float, est.physics), strict=True)),
    }


def _storm_json(storm: StormResult) -> dict:
    """The storm values of a verdict for HTTP: an unbounded brake margin becomes ``null``
    (when the JSON is written); a value that could not be worked out is left out."""
    ind = storm.indicators
    out: dict = {
        "runaway": [{"carriage": k, "speed": v} for k, v in storm.runaway],
        "brake_margin": {
            k: ind[f"brake_margin_{k}"] for k in ("trolley", "gantry") if f"brake_margin_{k}" in ind
        },
    }
    if "gust" in ind:
        out["gust"] = ind["gust"]
        out["gust_limits"] = {"pre_alarm": ind["gust_pre_alarm"], "alarm": ind["gust_alarm"]}
    return out


def _advice_flags(advice: dict | None) -> tuple[str, ...]:
    """The verdict message's advice flags from the advice JSON."""
    if not advice:
        return ()
    alarm = str(advice.get("wind_alarm", "normal"))
    flags = []
    if advice.get("stop_recommended"):
        flags.append("stop_recommended")
    if alarm in ("pre_alarm", "alarm"):
        flags.append("wind_pre_alarm")
    if alarm == "alarm":
        flags.append("wind_alarm")
    return tuple(flags)
