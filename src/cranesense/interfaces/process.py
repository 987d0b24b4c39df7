"""A publisher in a process of its own, fed by the service over a socket pair.

The OPC UA server and the Sparkplug node spend their time in Python (asyncua encodes, signs
and encrypts every message in Python): run as threads in the service, they hold the GIL and
the service's event loop waits for it, which pushes the verdict latency up and loses
datagrams. :class:`PublisherProcess` is the :class:`~cranesense.interfaces.VerdictSink` the
service sees instead: :meth:`~PublisherProcess.offer` notes the verdict in a
:class:`~cranesense.interfaces.Pending` (no I/O); ``rate`` times a second a timer on the
service's loop takes the noted verdicts, keeps those that changed since the last send, packs
them (:func:`pack`: plain tuples of what the publishers read) and sends one batch message.
The socket is non-blocking: when the child lags and the socket is full the batch is dropped
and counted (``pipe_dropped``), its verdicts noted again so that the next tick sends them (a
DANGER is not lost to a full socket), and the verdict path never waits.

The child is a fresh interpreter (``python -m cranesense.interfaces.process``, fork and exec:
nothing of the service's threads or locks is copied, as with multiprocessing's 'spawn', but
without re-importing the service's ``__main__``, the CLI with torch). It receives the
publisher's class and configuration as its first message, starts the publisher (its thread),
and answers ``ready`` or the one-line error that stopped it; then it hands each batch's
verdicts to the publisher and sends its counts back twice a second, which the parent keeps
in :attr:`PublisherProcess.counts` for ``/metrics``.

The socket pair is ``SOCK_SEQPACKET``: every message arrives whole or not at all, and the
child reads end-of-file when the service's end is closed. When the service dies (``kill
-9``) the child sees that end-of-file, or a changed parent pid (should another process still
hold the service's end), and leaves at once with ``os._exit``: no MQTT DISCONNECT, so the
broker publishes the NDEATH Will. ``stop()`` instead asks the child to stop its publisher
cleanly (the OPC UA server closes its sessions; the Sparkplug node publishes NDEATH and
disconnects) and waits for it to exit.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import pickle
import signal
import socket
import subprocess
import sys

from cranesense.interfaces import Pending, PublisherError

log = logging.getLogger("cranesense.interfaces")

INDICATORS: tuple[str, ...] = (
    "wheel_load_FL",
    "wheel_load_FR",
    "wheel_load_RL",
    "wheel_load_RR",
    "lateral_offset",
    "vertical_lift",
    "gantry_load_A1",
    "gantry_load_A2",
    "gantry_load_B1",
    "gantry_load_B2",
    "gantry_lift_A1",
    "gantry_lift_A2",
    "gantry_lift_B1",
    "gantry_lift_B2",
    "stability_margin",
)
"""The indicators the publishers read, in their packed order (the portal's absent, or NaN,
for a crane without one)."""
ADVICE: tuple[str, ...] = (
    "wind_mean",
    "wind_gust",
    "max_trolley_torque",
    "max_gantry_torque",
    "max_speed",
    "stop_recommended",
)
"""The advice fields the publishers read, in their packed order."""
MESSAGE_LIMIT = 48_000
"""Largest batch message [bytes]; bigger batches are split (a SEQPACKET message must fit the
socket's buffer whole)."""
SOCKET_BUFFER = 1 << 20
"""Asked-for send buffer [bytes]: about a second of batches for 500 cranes."""
REPORT_PERIOD = 0.5
"""How often the child sends its counts [s]."""
START_TIMEOUT = 120.0
"""Longest wait for the child's publisher to serve [s] (OPC UA imports four NodeSets)."""


def pack(v: dict) -> tuple:
    """The part of a service verdict the publishers read, as a tuple of plain values."""
    # on the service's loop for every crane each tick: list comprehensions, not generators
    ind = (v.get("indicators") or {}).get
    adv = v.get("advice")
    return (
        v["verdict"],
        tuple(v.get("reasons") or ()),
        tuple(v.get("criteria") or ()),
        v.get("data_age"),
        tuple([_plain(ind(k)) for k in INDICATORS]),
        None if adv is None else tuple([_plain(adv.get(k)) for k in ADVICE]),
        v.get("issued", 0.0),
    )


def unpack(p: tuple) -> dict:
    """A verdict dict (the fields :func:`pack` kept) from a packed tuple."""
    verdict, reasons, criteria, age, ind, adv, issued = p
    return {
        "verdict": verdict,
        "reasons": list(reasons),
        "criteria": list(criteria),
        "data_age": age,
        "indicators": {k: x for k, x in zip(INDICATORS, ind, strict=True) if x is not None},
        "advice": None if adv is None else dict(zip(ADVICE, adv, strict=True)),
        "issued": issued,
    }


def _plain(x):
    if x is None or x.__class__ is bool:
        return x
    x = float(x)
    return None if x != x else x  # NaN: no value


class PublisherProcess:
    """A publisher (an :class:`~cranesense.interfaces.opcua.OpcUaServer` or a
    :class:`~cranesense.interfaces.sparkplug.SparkplugNode`, not started) run in a child
    process, as a :class:`~cranesense.interfaces.VerdictSink`.

    Attributes the publisher reports (``url``, ``bdseq``) are copied from the child; the
    others (``config``, ``topic``) are read from the publisher given.
    """

    def __init__(self, publisher, rate: float | None = None) -> None:
        self.publisher = publisher
        self.name: str = publisher.name
        self.rate = float(rate if rate is not None else publisher.config.rate)
        self.pending = Pending()
        self.counts: dict[str, int] = {
            **dict.fromkeys(publisher.counts, 0),
            "pipe_sent": 0,
            "pipe_dropped": 0,
        }
        self.proc: subprocess.Popen | None = None
        self._sock: socket.socket | None = None
        self._last: dict[int, tuple] = {}
        self._timer: asyncio.TimerHandle | None = None
        self._ready: asyncio.Future | None = None
        self._stopped: asyncio.Future | None = None
        self._stopping = False

    def __getattr__(self, name: str):
        if name == "publisher":  # not yet set (unpickling, early errors)
            raise AttributeError(name)
        return getattr(self.publisher, name)

    # -- the service's side -----------------------------------------------------------

    def offer(self, crane_id: int, verdict: dict) -> None:
        self.pending.offer(crane_id, verdict)

    async def start(self) -> None:
        """Start the child; returns once its publisher serves, or raises
        :class:`~cranesense.interfaces.PublisherError` with the child's one-line error."""
        loop = asyncio.get_running_loop()
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        for s in (ours, theirs):
            with contextlib.suppress(OSError):
                s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER)
        try:
            self.proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "cranesense.interfaces.process",
                    str(theirs.fileno()),
                    str(os.getpid()),
                ],
                pass_fds=(theirs.fileno(),),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
            )
        finally:
            theirs.close()
        ours.setblocking(False)
        self._sock = ours
        self._ready = loop.create_future()
        self._stopped = loop.create_future()
        ours.send(pickle.dumps((type(self.publisher), self.publisher.config)))
        loop.add_reader(ours.fileno(), self._receive)
        try:
            await asyncio.wait_for(asyncio.shield(self._ready), START_TIMEOUT)
        except TimeoutError:
            self._kill()
            raise PublisherError(
                f"the {self.name} publisher did not start within {START_TIMEOUT:g} s"
            ) from None
        except PublisherError:
            await asyncio.to_thread(self._reap, 10.0)
            raise
        self._timer = loop.call_later(1.0 / self.rate, self._tick)

    async def stop(self) -> None:
        """Send what is noted, ask the child to stop its publisher, wait for it (10 s)."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._sock is None:
            return
        self._stopping = True
        loop = asyncio.get_running_loop()
        with contextlib.suppress(OSError):
            for batch in self._batches():
                await asyncio.wait_for(loop.sock_sendall(self._sock, batch), 5.0)
            await asyncio.wait_for(loop.sock_sendall(self._sock, pickle.dumps(("stop",))), 5.0)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.shield(self._stopped), 10.0)
        await asyncio.to_thread(self._reap, 5.0)
        self._close()

    def _tick(self) -> None:
        """One publishing period: send the changed verdicts, without ever waiting."""
        loop = asyncio.get_running_loop()
        self._timer = loop.call_later(1.0 / self.rate, self._tick)
        if self._sock is None:
            return
        taken = self.pending.take()
        changed = {}
        for cid, v in taken.items():
            p = pack(v)
            if self._last.get(cid, ())[:-1] != p[:-1]:  # the issue time alone is no change
                changed[cid] = p
        for message, cids in self._messages(changed):
            try:
                self._sock.send(message)
            except BlockingIOError:
                # the child lags: drop the batch, note its verdicts again (a newer verdict
                # offered later replaces them as usual, a DANGER stays until sent)
                self.counts["pipe_dropped"] += 1
                for cid in cids:
                    self.pending.offer(cid, taken[cid])
                continue
            except OSError:  # the child is gone (logged by _receive)
                return
            self.counts["pipe_sent"] += 1
            for cid in cids:
                self._last[cid] = changed[cid]

    def _batches(self) -> list[bytes]:
        """The noted verdicts as messages (for stop: sent however full the socket)."""
        changed = {cid: pack(v) for cid, v in self.pending.take().items()}
        return [m for m, _ in self._messages(changed)]

    def _messages(self, changed: dict[int, tuple]) -> list[tuple[bytes, list[int]]]:
        if not changed:
            return []
        items = list(changed.items())
        out: list[tuple[bytes, list[int]]] = []
        parts = [items]
        while parts:
            part = parts.pop(0)
            data = pickle.dumps(("batch", part), protocol=pickle.HIGHEST_PROTOCOL)
            if len(data) > MESSAGE_LIMIT and len(part) > 1:
                half = len(part) // 2
                parts[:0] = [part[:half], part[half:]]
                continue
            out.append((data, [cid for cid, _ in part]))
        return out

    def _receive(self) -> None:
        """The child's messages: ready or error, counts, stopped; end-of-file when it ends."""
        while self._sock is not None:
            try:
                data = self._sock.recv(1 << 16)
            except BlockingIOError:
                return
            except OSError:
                data = b""
            if not data:
                self._ended()
                return
            kind, *rest = pickle.loads(data)
            if kind == "error":
                if not self._ready.done():
                    self._ready.set_exception(PublisherError(rest[0]))
                continue
            counts, attrs = rest
            self.counts.update(counts)
            for name, value in attrs.items():
                setattr(self, name, value)
            if kind == "ready" and not self._ready.done():
                self._ready.set_result(None)
            elif kind == "stopped" and not self._stopped.done():
                self._stopped.set_result(None)

    def _ended(self) -> None:
        asyncio.get_running_loop().remove_reader(self._sock.fileno())
        code = self.proc.poll() if self.proc is not None else None
        if not self._ready.done():
            self._ready.set_exception(
                PublisherError(f"the {self.name} publisher process ended at start (code {code})")
            )
        elif not self._stopping and self._ready.exception() is None:
            log.error("the %s publisher process ended (code %s)", self.name, code)
        if not self._stopped.done():
            self._stopped.set_result(None)
        self._sock.close()
        self._sock = None

    def _reap(self, timeout: float) -> None:
        if self.proc is None:
            return
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            log.warning("the %s publisher process did not stop: killed", self.name)
            self._kill()

    def _kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._close()

    def _close(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = None


# -- the child's side -----------------------------------------------------------------


def _attrs(publisher) -> dict:
    return {k: getattr(publisher, k) for k in ("url", "bdseq") if hasattr(publisher, k)}


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    if isinstance(exc, PublisherError | ValueError) and text:
        return text[0]
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


async def _child(sock: socket.socket, parent: int) -> None:
    loop = asyncio.get_running_loop()
    sock.setblocking(False)

    async def send(*message) -> None:
        await loop.sock_sendall(sock, pickle.dumps(message))

    def gone() -> None:
        # the service died: leave now, without a clean stop, so that the broker sends our
        # NDEATH Will and the OPC UA clients see the server vanish
        os._exit(0)

    data = await loop.sock_recv(sock, 1 << 20)
    if not data:
        gone()
    cls, config = pickle.loads(data)
    try:
        publisher = cls(config)
        await publisher.start()
    except BaseException as exc:  # the service must hear of it as one line
        await send("error", _one_line(exc))
        return
    await send("ready", dict(publisher.counts), _attrs(publisher))

    async def report() -> None:
        while True:
            await asyncio.sleep(REPORT_PERIOD)
            if os.getppid() != parent:
                gone()
            await send("counts", dict(publisher.counts), _attrs(publisher))

    reporter = loop.create_task(report())
    try:
        while True:
            try:
                data = await loop.sock_recv(sock, 1 << 20)
            except OSError:
                data = b""
            if not data:
                gone()
            message = pickle.loads(data)
            if message[0] == "stop":
                break
            for cid, packed in message[1]:
                publisher.offer(cid, unpack(packed))
    finally:
        reporter.cancel()
    await publisher.stop()
    with contextlib.suppress(OSError):
        await send("stopped", dict(publisher.counts), _attrs(publisher))


CHILD_NICENESS = 10
"""How much lower than the service a publisher (or the store's writer) asks to be scheduled."""


def yield_to_the_service(niceness: int = CHILD_NICENESS) -> None:
    """Lower this process's scheduling priority below the service's.

    When the cores are all busy the verdict path should get one first: a publisher catches up
    from its socket (the service's sends never wait on it), while a late verdict stays late.
    Raising a priority needs privileges, lowering one does not.
    """
    with contextlib.suppress(OSError, AttributeError):  # AttributeError: no os.nice (Windows)
        os.nice(niceness)


def main(argv: list[str]) -> None:
    """The child process: ``python -m cranesense.interfaces.process FD PARENT_PID``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group: the service stops us
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s: %(message)s")
    fd, parent = int(argv[0]), int(argv[1])
    if os.getppid() != parent:  # the service died before we ran
        os._exit(0)
    yield_to_the_service()
    sock = socket.socket(fileno=fd)
    asyncio.run(_child(sock, parent))
    # the publisher's thread has been joined by its stop(); a stuck one must not keep us
    os._exit(0)


if __name__ == "__main__":
    main(sys.argv[1:])
