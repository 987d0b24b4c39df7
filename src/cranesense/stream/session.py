"""One crane's session in the service: sequence checks, held sensor values, staleness.

Times are seconds; ``received`` times come from the service's monotonic clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

SEQUENCE_SPACE = 1 << 32


def step_phase(ordinal: int, samples_per_step: float = 2.0) -> float:
    """The model clock's phase for the ``ordinal``-th crane, as a fraction of the period.

    ``samples_per_step`` is the sample rate over the model's rate. The phases are the base-2
    van der Corput sequence (0, 1/2, 1/4, 3/4, ...) put onto the samples that fall in one
    period, so that any run of consecutive cranes spreads evenly over them. Cranes whose
    sample clocks are aligned (a station's PLCs synchronised to one time source) then do not
    all fall due on the same sample, and each tick lands on a nominal sample time, as far from
    the step's early-sample tolerance as phase 0. A stream no faster than the model (fewer
    than two samples a step) has nothing to spread: phase 0.
    """
    slots = math.floor(samples_per_step + 1e-9)
    if slots < 2:
        return 0.0
    vdc, unit, k = 0.0, 0.5, ordinal
    while k:
        if k & 1:
            vdc += unit
        k >>= 1
        unit /= 2
    return math.floor(vdc * slots) / samples_per_step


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
    keep_readings
        Keep every reading until :meth:`take_readings` (the fusion loop filters them all),
        not only the newest value of each channel.
    phase
        Where in its period the model clock steps, as a fraction of the period after the
        first sample (:func:`step_phase`); 0 steps at the first sample.
    """

    crane_id: int
    window: int = 64
    keep_readings: bool = False
    phase: float = 0.0
    newest: int | None = None
    values: dict[str, float] = field(default_factory=dict)
    sensor_time: float = float("nan")
    received: float = float("-inf")
    _anchor: float = float("nan")  # the model clock's tick 0 and how many ticks have passed:
    _ticks: int = 0  # summing the period step by step would drift (0.02 s at 1.8e9 s: -3 ms/h)
    _last_step: float = float("-inf")
    verdict: dict | None = None
    stale: bool = False
    model_version: int | None = None
    fusion: object | None = None  # the fusion loop's last state (the service's Fused)
    readings: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    steps: list[tuple[float, dict[str, float]]] = field(default_factory=list)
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
        if self.keep_readings:  # whole samples: split per channel when taken, once a step
            self.readings.append((sensor_time, values))
        return True

    def step_due(self, sensor_time: float, period: float, early: float | None = None) -> bool:
        """Whether a model step is due at ``sensor_time`` (the newest sample's time) [s].

        Steps keep to a clock of ``period`` whose ticks start ``phase`` periods after the
        first sample, so a stream faster than the model (100 Hz samples, a 50 Hz model) steps
        the model at its own rate; a sample up to ``early`` seconds before a tick counts as on
        time (default a tenth of the period): timestamps carry jitter, and the clock starts at
        the first sample's. The service passes half a sample interval, as far as can be from
        the samples either side. After a gap the step is at once and the clock keeps its
        phase: the next step is at its first tick at least 0.9 period later. A sender's clock
        set back (:meth:`clock_set_back`) starts the clock again from that sample, with its
        phase, so that the crane is still judged; the steps and readings held from before,
        stamped later, are dropped. Each due step's time and the values held then are queued
        for :meth:`take_steps`.
        """
        set_back = self.clock_set_back(sensor_time, period)
        if set_back:
            # what is held from before is stamped later: judged or filtered after this sample,
            # it would run the model and the filters backwards in time
            self.readings = [r for r in self.readings if r[0] <= sensor_time]
            self.steps = [s for s in self.steps if s[0] <= sensor_time]
        if set_back or math.isnan(self._anchor):
            self._anchor, self._ticks = sensor_time + self.phase * period, 0
            self._last_step = -math.inf
        tick = self._anchor + self._ticks * period
        if sensor_time < tick - (0.1 * period if early is None else early):
            return False
        if sensor_time - tick > period:
            self._ticks += math.ceil((sensor_time + 0.9 * period - tick) / period)
        else:
            self._ticks += 1
        self._last_step = sensor_time
        self.steps.append((sensor_time, dict(self.values)))
        return True

    @property
    def last_step(self) -> float:
        """Sensor time of the last model step [s] (``-inf`` before the first)."""
        return self._last_step

    def clock_set_back(self, sensor_time: float, period: float) -> bool:
        """Whether the newest sample, stamped ``sensor_time`` [s], sets the sender's clock back:
        more than a ``period`` before the last step (a PLC's clock corrected; jitter is less)."""
        return sensor_time < self._last_step - period

    def take_steps(self) -> list[tuple[float, dict[str, float]]]:
        """The steps due since the last call (sensor time, values held), oldest first."""
        out, self.steps = self.steps, []
        return out

    def take_readings(self, until: float = float("inf")) -> dict[str, tuple[float, ...]]:
        """The readings held up to sensor time ``until`` [s], per channel, oldest first.

        Later ones (already received when a step is judged late) stay for the next step.
        """
        held = self.readings
        k = 0
        while k < len(held) and held[k][0] <= until:
            k += 1
        if k == 0:
            return {}
        taken = held[:k]
        del held[:k]
        if k == 1:
            return {name: (v,) for name, v in taken[0][1].items()}
        out: dict[str, list[float]] = {}
        for _, values in taken:
            for name, v in values.items():
                got = out.get(name)
                if got is None:
                    out[name] = [v]
                else:
                    got.append(v)
        return {name: tuple(v) for name, v in out.items()}

    def age(self, now: float) -> float:
        """Seconds since the last valid sample was received."""
        return now - self.received
