"""The plant's interfaces: an OPC UA server (OPC 40020 Cranes & Hoists), a Sparkplug B edge
node over MQTT, and the HTTP API's bearer tokens.

Each publisher is a :class:`VerdictSink`: the service hands it every verdict with
:meth:`~VerdictSink.offer`, which only notes the verdict (no I/O, no await); the publisher's
own thread, with its own event loop, sends the noted verdicts at its configured rate. The
verdict path thus never waits for a network peer, and a slow client or a dead broker cannot
hold up the verdicts. ``cranesense serve`` runs each publisher in a process of its own
(:class:`cranesense.interfaces.process.PublisherProcess`), so that its Python work does not
hold the service's GIL either.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import threading
from typing import Protocol
from urllib.parse import ParseResult

SEVERITY = {"SAFE": 0, "WARNING": 1, "DANGER": 2, "UNKNOWN": 3}
"""Verdicts by severity; UNKNOWN ranks above DANGER (never read a crane without data as safe)."""


class PublisherError(RuntimeError):
    """A publisher could not start (a one-line message for the user)."""


def url_port(url: str, parsed: ParseResult) -> int | None:
    """The port of ``parsed`` (``urlparse(url)``), None if it names none; a ValueError naming
    ``url`` if it is out of range (urllib's own names no URL)."""
    try:
        return parsed.port
    except ValueError:
        raise ValueError(f"{url!r}: the port must be 0-65535") from None


class VerdictSink(Protocol):
    """What the service asks of a publisher."""

    def offer(self, crane_id: int, verdict: dict) -> None:
        """Note a crane's new verdict (the service's verdict dict); must not block."""
        ...

    async def start(self) -> None: ...

    async def stop(self) -> None: ...


class ThreadedPublisher:
    """A :class:`VerdictSink` whose work runs in a thread with its own event loop.

    Subclasses set :attr:`thread_name` and implement ``_main`` (the thread's body), which sets
    ``_loop`` and ``_stopping`` and resolves ``_ready`` once it serves (or fails: the starter
    hears of it, rather than hang).
    """

    thread_name = "cranesense-publisher"

    def __init__(self) -> None:
        self.pending = Pending()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._ready: concurrent.futures.Future = concurrent.futures.Future()

    def offer(self, crane_id: int, verdict: dict) -> None:
        self.pending.offer(crane_id, verdict)

    def _main(self) -> None:
        raise NotImplementedError

    async def start(self) -> None:
        """Start the thread; returns once it serves (raises what stopped it)."""
        self._thread = threading.Thread(target=self._main, name=self.thread_name, daemon=True)
        self._thread.start()
        await asyncio.wrap_future(self._ready)

    async def stop(self) -> None:
        """Tell the thread's loop to stop and wait for the thread (at most 10 s)."""
        if self._loop is not None and self._stopping is not None:
            self._loop.call_soon_threadsafe(self._stopping.set)
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 10.0)


def collector(sinks: list):
    """A Prometheus collector of the publishers' counts: ``cranesense_<name>_<count>``."""
    from prometheus_client.core import CounterMetricFamily
    from prometheus_client.registry import Collector

    class _Counts(Collector):
        def collect(self):
            for sink in sinks:
                for key, n in getattr(sink, "counts", {}).items():
                    yield CounterMetricFamily(f"cranesense_{sink.name}_{key}", key, n)

    return _Counts()


class Pending:
    """The verdicts offered since the publisher last took them, one per crane.

    A verdict more severe than the one waiting is kept until it has been taken, so a DANGER
    that lasts less than a publishing period is still published once.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._held: dict[int, dict] = {}

    def offer(self, crane_id: int, verdict: dict) -> None:
        with self._lock:
            held = self._held.get(crane_id)
            if held is None or SEVERITY[verdict["verdict"]] >= SEVERITY[held["verdict"]]:
                self._held[crane_id] = verdict

    def take(self) -> dict[int, dict]:
        """Every crane's waiting verdict, oldest crane first; empties the store."""
        with self._lock:
            held, self._held = self._held, {}
        return held
