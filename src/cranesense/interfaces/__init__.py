"""The plant's interfaces: an OPC UA server (OPC 40020 Cranes & Hoists), a Sparkplug B edge
node over MQTT, and the HTTP API's bearer tokens.

Each publisher is a :class:`VerdictSink`: the service hands it every verdict with
:meth:`~VerdictSink.offer`, which only notes the verdict (no I/O, no await); the publisher's
own thread, with its own event loop, sends the noted verdicts at its configured rate. The
verdict path thus never waits for a network peer, and a slow client or a dead broker cannot
hold up the verdicts.
"""

from __future__ import annotations

import threading
from typing import Protocol

SEVERITY = {"SAFE": 0, "WARNING": 1, "DANGER": 2, "UNKNOWN": 3}
"""Verdicts by severity; UNKNOWN ranks above DANGER (never read a crane without data as safe)."""


class VerdictSink(Protocol):
    """What the service asks of a publisher."""

    def offer(self, crane_id: int, verdict: dict) -> None:
        """Note a crane's new verdict (the service's verdict dict); must not block."""
        ...

    async def start(self) -> None: ...

    async def stop(self) -> None: ...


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
