"""The MQTT Sparkplug B edge node: the service an Edge Node, each crane a Device.

Topics ``spBv1.0/<group>/<NBIRTH|NDEATH|DBIRTH|DDATA|DDEATH|NCMD>/<node>[/crane-<id>]``;
payloads are Sparkplug B protobuf (the Eclipse Tahu ``sparkplug_b.proto``, compiled to
:mod:`cranesense.interfaces.proto.sparkplug_b_pb2`). What the node does, per the Sparkplug 3.0
specification:

- NDEATH is the MQTT Will (QoS 1) with the ``bdSeq`` of this connection; ``bdSeq`` goes up by
  one per connection and is kept in a file, so a restart does not reuse the last one. NBIRTH
  carries the same ``bdSeq``, ``seq`` 0 and ``Node Control/Rebirth``; every later message
  counts ``seq`` up, 255 wrapping to 0.
- A crane's DBIRTH has every metric with its alias (unique in the node); DDATA carries the
  metrics that changed, by alias. A crane going UNKNOWN gets DDATA (its reasons) then DDEATH;
  its next verdict a DBIRTH again.
- ``Node Control/Rebirth`` in an NCMD publishes NBIRTH and every DBIRTH again; a malformed
  command is counted and ignored.
- The connection is retried with back-off (0.5 s doubling to 30 s). Meanwhile the changes are
  kept, at most ``buffer`` of them (the oldest dropped and counted); after the next connection
  and its births they are sent as DDATA with ``is_historical`` set, so a host stores them
  without taking them for the present.

Why a thin layer on aiomqtt rather than pysparkplug 0.6.1: that library registers its Will at
QoS 0 and restarts ``bdSeq`` at every start, both against the specification.

The node runs in its own thread and event loop; :meth:`SparkplugNode.offer` only notes the
verdict and the node publishes the changes ``rate`` times a second. ``start()`` returns after
the first connection attempt: a broker that refuses the log-in is a :class:`SparkplugError`;
a broker that cannot be reached is logged and tried again while the service runs.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import ssl
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

from cranesense.interfaces import PublisherError, ThreadedPublisher, url_port
from cranesense.interfaces.proto import sparkplug_b_pb2 as pb

log = logging.getLogger("cranesense.sparkplug")

NAMESPACE = "spBv1.0"
REBIRTH = "Node Control/Rebirth"
INT64, UINT64, DOUBLE, BOOLEAN, STRING = 4, 8, 10, 11, 12  # Sparkplug B DataType codes

# (metric, verdict dict group, key, datatype); the order fixes the aliases
METRICS: tuple[tuple[str, str, str, int], ...] = (
    ("verdict", "", "verdict", STRING),
    ("reasons", "", "reasons", STRING),
    ("criteria", "", "criteria", STRING),
    ("wheel_load/FL", "indicators", "wheel_load_FL", DOUBLE),
    ("wheel_load/FR", "indicators", "wheel_load_FR", DOUBLE),
    ("wheel_load/RL", "indicators", "wheel_load_RL", DOUBLE),
    ("wheel_load/RR", "indicators", "wheel_load_RR", DOUBLE),
    ("offset/lateral", "indicators", "lateral_offset", DOUBLE),
    ("offset/vertical_lift", "indicators", "vertical_lift", DOUBLE),
    ("wind/mean", "advice", "wind_mean", DOUBLE),
    ("wind/gust", "advice", "wind_gust", DOUBLE),
    ("advice/max_trolley_torque", "advice", "max_trolley_torque", DOUBLE),
    ("advice/max_gantry_torque", "advice", "max_gantry_torque", DOUBLE),
    ("advice/max_speed", "advice", "max_speed", DOUBLE),
    ("advice/stop_recommended", "advice", "stop_recommended", BOOLEAN),
    # the portal's, after the trolley's so that those keep their aliases
    ("corner_load/A1", "indicators", "gantry_load_A1", DOUBLE),
    ("corner_load/A2", "indicators", "gantry_load_A2", DOUBLE),
    ("corner_load/B1", "indicators", "gantry_load_B1", DOUBLE),
    ("corner_load/B2", "indicators", "gantry_load_B2", DOUBLE),
    ("corner_lift/A1", "indicators", "gantry_lift_A1", DOUBLE),
    ("corner_lift/A2", "indicators", "gantry_lift_A2", DOUBLE),
    ("corner_lift/B1", "indicators", "gantry_lift_B1", DOUBLE),
    ("corner_lift/B2", "indicators", "gantry_lift_B2", DOUBLE),
    ("stability_margin", "indicators", "stability_margin", DOUBLE),
)
UNITS = {
    "wheel_load": "N",
    "corner_load": "N",
    "corner_lift": "m",
    "offset": "m",
    "wind": "m/s",
    "advice/max_trolley_torque": "N*m",
    "advice/max_gantry_torque": "N*m",
    "advice/max_speed": "m/s",
}
REFUSED = frozenset({4, 5, 134, 135})
"""CONNACK codes of a refused log-in (MQTT 3.1.1: bad user name or password, not authorized;
MQTT 5: the same)."""
REASON_SEPARATOR = "; "
"""``reasons`` and ``criteria`` are one string each, the items joined by this."""


class SparkplugError(PublisherError):
    """The edge node could not start (a one-line message for the user)."""


@dataclass(frozen=True)
class SparkplugConfig:
    """How the edge node reaches its broker.

    Parameters
    ----------
    url
        ``mqtt://HOST:PORT`` or ``mqtts://HOST:PORT`` (TLS, the server certificate checked).
    username, password
        The broker log-in, or None.
    group, node
        The Sparkplug group id and edge node id.
    state
        Folder for the ``bdSeq`` kept across restarts.
    ca_file
        CA certificates for ``mqtts`` (None: the system's).
    rate
        How often the changes are published [Hz].
    buffer
        Most changes kept while the broker is away.
    """

    url: str
    username: str | None
    password: str | None
    group: str
    node: str
    state: Path
    ca_file: Path | None = None
    rate: float = 10.0
    buffer: int = 50_000
    keepalive: int = 10


def parse_url(url: str) -> tuple[str, int, bool]:
    """``mqtt[s]://HOST:PORT`` -> (host, port, tls); a ValueError says what is wrong."""
    u = urlparse(url)
    if u.scheme not in ("mqtt", "mqtts") or not u.hostname:
        raise ValueError(f"{url!r}: expected mqtt://HOST:PORT or mqtts://HOST:PORT")
    tls = u.scheme == "mqtts"
    return u.hostname, url_port(url, u) or (8883 if tls else 1883), tls


def read_credentials(path: Path) -> tuple[str, str]:
    """``user:password`` from the first line of a file (ValueError if not so)."""
    line = path.read_text().splitlines()[0] if path.read_text().strip() else ""
    user, sep, password = line.strip().partition(":")
    if not sep or not user:
        raise ValueError(f"{path}: expected one line user:password")
    return user, password


def _valid_id(text: str, what: str) -> str:
    if not text or any(c in text for c in "/+#") or text.strip() != text:
        raise ValueError(f"{what} {text!r}: no '/', '+', '#' or surrounding spaces")
    return text


class SparkplugNode(ThreadedPublisher):
    """The Sparkplug B edge node as a :class:`~cranesense.interfaces.VerdictSink`."""

    thread_name = "cranesense-mqtt"  # stopping it publishes NDEATH and disconnects

    def __init__(self, config: SparkplugConfig) -> None:
        super().__init__()
        self.config = config
        parse_url(config.url)
        _valid_id(config.group, "--mqtt-group")
        _valid_id(config.node, "--mqtt-node")
        self.name = "sparkplug"
        self.counts = dict.fromkeys(
            ("published", "buffered", "dropped", "connects", "rebirths", "bad_commands"), 0
        )
        self.bdseq: int | None = None
        self.connected = threading.Event()
        self._seq = 0
        self._cranes: dict[int, dict] = {}  # crane -> {"values": {...}, "born": bool}
        self._buffer: deque[tuple[int, int, list]] = deque()
        self._client = None

    def topic(self, kind: str, crane_id: int | None = None) -> str:
        t = f"{NAMESPACE}/{self.config.group}/{kind}/{self.config.node}"
        return t if crane_id is None else f"{t}/crane-{crane_id}"

    # -- bdSeq ------------------------------------------------------------------------

    def _bdseq_file(self) -> Path:
        return self.config.state / f"sparkplug-bdseq-{self.config.group}-{self.config.node}"

    def _next_bdseq(self) -> int:
        """The next connection's bdSeq, written to disk before it is used."""
        path = self._bdseq_file()
        try:
            last = int(path.read_text().strip())
        except (OSError, ValueError):
            last = -1
        value = (last + 1) % 256
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w") as f:
            f.write(f"{value}\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        return value

    # -- the node's thread ------------------------------------------------------------

    def _main(self) -> None:
        try:
            asyncio.run(self._run())
        except BaseException as exc:
            if not self._ready.done():
                self._ready.set_exception(exc)
            else:
                log.exception("Sparkplug node failed")

    async def _run(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        ticker = asyncio.create_task(self._tick_loop())
        try:
            await self._connect_loop()
        finally:
            ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await ticker

    async def _connect_loop(self) -> None:
        import aiomqtt

        cfg = self.config
        host, port, tls = parse_url(cfg.url)
        context = None
        if tls:
            context = ssl.create_default_context(
                cafile=str(cfg.ca_file) if cfg.ca_file is not None else None
            )
        delay = 0.5
        while not self._stopping.is_set():
            bdseq = self._next_bdseq()
            will = aiomqtt.Will(self.topic("NDEATH"), self._death(bdseq), qos=1)
            client = aiomqtt.Client(
                host,
                port,
                username=cfg.username,
                password=cfg.password,
                identifier=f"cranesense-{cfg.group}-{cfg.node}",
                will=will,
                clean_session=True,
                keepalive=cfg.keepalive,
                tls_context=context,
                timeout=5.0,
            )
            try:
                async with client:
                    if not self._ready.done():
                        self._ready.set_result(None)
                    self.bdseq = bdseq
                    self.counts["connects"] += 1
                    delay = 0.5
                    await client.subscribe(self.topic("NCMD"), qos=1)
                    # the births first, then what was kept, then the deaths (no data
                    # may follow a DDEATH); the live changes wait for the births (kept
                    # meanwhile, as while away): a DDATA between the NBIRTH and its crane's
                    # DBIRTH would reach a host that has not seen the crane's metrics
                    await self._birth(client, deaths=False)
                    self._client = client
                    self.connected.set()
                    await self._flush(client)
                    await self._deaths(client)
                    listen = asyncio.create_task(self._listen(client))
                    stop = asyncio.create_task(self._stopping.wait())
                    await asyncio.wait({listen, stop}, return_when=asyncio.FIRST_COMPLETED)
                    for task in (listen, stop):
                        task.cancel()
                    self._client = None
                    self.connected.clear()
                    if self._stopping.is_set():
                        # a clean end: say so, as the Will would have
                        with contextlib.suppress(aiomqtt.MqttError):
                            await client.publish(self.topic("NDEATH"), self._death(bdseq), qos=1)
                    else:
                        listen.result()  # raises the MqttError that ended it
            except aiomqtt.MqttError as exc:
                self._client = None
                self.connected.clear()
                code = getattr(getattr(exc, "rc", None), "value", getattr(exc, "rc", None))
                if not self._ready.done() and code in REFUSED:
                    # a log-in the broker refuses will not get better by trying again
                    raise SparkplugError(f"--mqtt {cfg.url}: the broker refused: {exc}") from None
                if not self._ready.done():
                    self._ready.set_result(None)  # the broker is away: serve, and keep trying
                log.warning("MQTT %s: %s; again in %.1f s", cfg.url, exc, delay)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stopping.wait(), delay)
                delay = min(30.0, delay * 2)

    async def _listen(self, client) -> None:
        async for message in client.messages:
            self._command(bytes(message.payload))

    def _command(self, data: bytes) -> None:
        """An NCMD: a rebirth request publishes the births again; anything else is ignored."""
        try:
            payload = pb.Payload.FromString(data)
        except Exception:  # protobuf's DecodeError, or worse: a bad command must not stop us
            self.counts["bad_commands"] += 1
            log.warning("Sparkplug: ignored a malformed NCMD (%d bytes)", len(data))
            return
        for m in payload.metrics:
            if (m.name == REBIRTH or (not m.name and m.alias == 1)) and m.boolean_value:
                self.counts["rebirths"] += 1
                if self._client is not None:
                    asyncio.get_running_loop().create_task(self._birth(self._client))
                return
        self.counts["bad_commands"] += 1
        log.warning("Sparkplug: ignored an NCMD without %s = true", REBIRTH)

    # -- messages ---------------------------------------------------------------------

    def _death(self, bdseq: int) -> bytes:
        p = pb.Payload(timestamp=_ms())
        m = p.metrics.add(name="bdSeq", timestamp=p.timestamp, datatype=INT64)
        m.long_value = bdseq
        return p.SerializeToString()

    def _next_seq(self) -> int:
        seq = self._seq
        self._seq = (self._seq + 1) % 256
        return seq

    async def _birth(self, client, deaths: bool = True) -> None:
        """NBIRTH (seq 0) and a DBIRTH per known crane; then DDEATH for those UNKNOWN."""
        self._seq = 0
        p = pb.Payload(timestamp=_ms(), seq=self._next_seq())
        m = p.metrics.add(name="bdSeq", timestamp=p.timestamp, datatype=INT64)
        m.long_value = self.bdseq or 0
        m = p.metrics.add(name=REBIRTH, alias=1, timestamp=p.timestamp, datatype=BOOLEAN)
        m.boolean_value = False
        await self._publish(client, self.topic("NBIRTH"), p)
        for cid, crane in list(self._cranes.items()):
            await self._publish(client, self.topic("DBIRTH", cid), self._dbirth(cid, crane))
            crane["born"] = True
        if deaths:
            await self._deaths(client)

    async def _deaths(self, client) -> None:
        for cid, crane in list(self._cranes.items()):
            if crane["born"] and crane["values"]["verdict"] == "UNKNOWN":
                await self._publish(client, self.topic("DDEATH", cid), self._ddeath())
                crane["born"] = False

    def _dbirth(self, cid: int, crane: dict) -> pb.Payload:
        p = pb.Payload(timestamp=crane["time"], seq=self._next_seq())
        for k, (name, _, _, dtype) in enumerate(METRICS):
            m = p.metrics.add(name=name, alias=_alias(cid, k), timestamp=crane["time"])
            m.datatype = dtype
            _set(m, crane["values"][name])
            unit = UNITS.get(name) or UNITS.get(name.split("/")[0])
            if unit:
                m.properties.keys.append("engUnit")
                m.properties.values.add(type=STRING, string_value=unit)
        return p

    def _ddeath(self) -> pb.Payload:
        return pb.Payload(timestamp=_ms(), seq=self._next_seq())

    def _ddata(self, cid: int, when: int, changed: list, historical: bool) -> pb.Payload:
        p = pb.Payload(timestamp=when, seq=self._next_seq())
        for k, value in changed:
            m = p.metrics.add(alias=_alias(cid, k), timestamp=when, datatype=METRICS[k][3])
            m.is_historical = historical
            _set(m, value)
        return p

    async def _publish(self, client, topic: str, payload: pb.Payload) -> None:
        await client.publish(topic, payload.SerializeToString(), qos=0)
        self.counts["published"] += 1

    # -- the changes ------------------------------------------------------------------

    async def _tick_loop(self) -> None:
        period = 1.0 / self.config.rate
        while True:
            await asyncio.sleep(period)
            try:
                await self._tick()
            except Exception:  # publishing must go on
                log.exception("Sparkplug update failed")

    async def _tick(self) -> None:
        import aiomqtt

        for cid, v in self.pending.take().items():
            values = _metrics(v)
            when = int(v.get("issued", time.time()) * 1000)
            crane = self._cranes.get(cid)
            client = self._client
            if crane is None:
                crane = self._cranes[cid] = {"values": values, "born": False, "time": when}
                changed = list(enumerate(values.values()))
            else:
                old = crane["values"]
                changed = [(k, x) for k, (name, x) in enumerate(values.items()) if old[name] != x]
                crane["values"], crane["time"] = values, when
            unknown = values["verdict"] == "UNKNOWN"
            if client is None:
                if changed:
                    self._keep(cid, when, changed)
                continue
            try:
                if not crane["born"]:
                    if unknown:
                        continue
                    await self._publish(client, self.topic("DBIRTH", cid), self._dbirth(cid, crane))
                    crane["born"] = True
                    continue
                if changed:
                    await self._publish(
                        client, self.topic("DDATA", cid), self._ddata(cid, when, changed, False)
                    )
                if unknown:
                    await self._publish(client, self.topic("DDEATH", cid), self._ddeath())
                    crane["born"] = False
            except aiomqtt.MqttError:
                if changed:
                    self._keep(cid, when, changed)

    def _keep(self, cid: int, when: int, changed: list) -> None:
        if len(self._buffer) >= self.config.buffer:
            self._buffer.popleft()
            self.counts["dropped"] += 1
        self._buffer.append((cid, when, changed))
        self.counts["buffered"] += 1

    async def _flush(self, client) -> None:
        """Send what was kept while the broker was away, as historical DDATA, oldest first."""
        sent = 0
        while self._buffer:
            cid, when, changed = self._buffer[0]
            await self._publish(
                client, self.topic("DDATA", cid), self._ddata(cid, when, changed, True)
            )
            self._buffer.popleft()
            sent += 1
            if sent % 50 == 0:
                await asyncio.sleep(0)  # let the live changes and commands through
        if sent:
            log.warning("Sparkplug: sent %d changes kept while the broker was away", sent)


def _alias(cid: int, k: int) -> int:
    """A metric's alias, unique in the node (1 is the node's rebirth control)."""
    return (cid << 8) + k + 2


def _metrics(v: dict) -> dict:
    groups = {"": v, "indicators": v.get("indicators") or {}, "advice": v.get("advice") or {}}
    out = {}
    for name, group, key, dtype in METRICS:
        x = groups[group].get(key)
        if dtype == STRING:
            x = REASON_SEPARATOR.join(x) if isinstance(x, list | tuple) else str(x or "")
        elif dtype == BOOLEAN:
            x = None if x is None else bool(x)
        else:
            x = None if x is None or not math.isfinite(float(x)) else float(x)
        out[name] = x
    return out


def _set(m, value) -> None:
    if value is None:
        m.is_null = True
    elif m.datatype == STRING:
        m.string_value = value
    elif m.datatype == BOOLEAN:
        m.boolean_value = value
    else:
        m.double_value = value


def _ms() -> int:
    return int(time.time() * 1000)
