"""One crane's session in the service: sequence checks, held sensor values, staleness.

Times are seconds; ``received`` times come from the service's monotonic clock.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

SEQUENCE_SPACE = 1 << 32


def sequence_ahead(a: int, b: int) -> int:
    """Signed distance from ``b`` to ``a`` in wrap-around sequence arithmetic (RFC 1982)."""
    d = (a - b) % SEQUENCE_SPACE
    return d - SEQUENCE_SPACE if d >= SEQUENCE_SPACE // 2 else d


@dataclass
class Session:
    """What the service knows about one crane.

    Parameters
    ----------
    crane_id
        The crane's id from the datagram header.
    window
        How far back (in sequence numbers) a datagram may arrive out of order and still be
        accepted; older ones are ``late``.
    """

    crane_id: int
    window: int = 64
    newest: int | None = None
    values: dict[str, float] = field(default_factory=dict)
    sensor_time: float = float("nan")
    received: float = float("-inf")
    last_step_time: float = float("-inf")
    verdict: dict | None = None
    stale: bool = False
    _seen: deque[int] = field(default_factory=deque)
    _seen_set: set[int] = field(default_factory=set)

    def admit(self, sequence: int) -> str | None:
        """Check a sequence number: None if accepted, else ``duplicate`` or ``late``."""
        if sequence in self._seen_set:
            return "duplicate"
        if self.newest is not None and sequence_ahead(sequence, self.newest) <= -self.window:
            return "late"
        self._seen.append(sequence)
        self._seen_set.add(sequence)
        if len(self._seen) > 2 * self.window:
            self._seen_set.discard(self._seen.popleft())
        return None

    def apply(
        self, sequence: int, sensor_time: float, values: dict[str, float], received: float
    ) -> bool:
        """Hold an accepted sample's values if it is the newest; True if it was."""
        self.received = max(self.received, received)
        self.stale = False
        if self.newest is not None and sequence_ahead(sequence, self.newest) < 0:
            return False  # reordered: stored, but newer values are already held
        self.newest = sequence
        self.sensor_time = sensor_time
        self.values.update(values)
        return True

    def age(self, now: float) -> float:
        """Seconds since the last valid sample was received."""
        return now - self.received
