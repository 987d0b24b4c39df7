"""Pre-processing: one Kalman filter per sensor channel, on the model's clock, with health flags.

Every model step each filter predicts to the step's time (this is the alignment: a 4 Hz
anemometer is held and a 100 Hz inclinometer averaged onto the 50 Hz model clock), then folds in
the readings that arrived. Models, and why:

- random walk (:class:`~cranesense.fusion.kalman.ScalarKalman`) for quasi-static channels (the
  wheel-rail gaps, the lateral offset, the rope tension) and for the drives and the wind, whose
  process noise follows the signal's own rate of change; the gains come out near one for the
  precise drive signals and about 0.13 for the 0.5 mm gap sensors at 50 Hz;
- constant velocity (:class:`~cranesense.fusion.kalman.ConstantVelocity`: angle and rate,
  white acceleration) for the swing angles, which oscillate
  at the pendulum period: a random walk would lag the swing.

A reading more than ``gate`` standard deviations off the prediction is rejected (an outlier);
many rejections in a row mean the signal really jumped and the filter restarts from it. A
channel is flagged ``dead`` without readings for ``max(5 periods, 0.5 s)``, ``stuck`` when its
last 20 readings are identical (real sensor noise never repeats exactly), ``spiking`` when 3 of
its last 50 readings were rejected. A dead or stuck channel's readings are not used.
SI units, as the channels.
"""

from __future__ import annotations

import math
from collections import deque

from cranesense.fusion.kalman import ConstantVelocity, ScalarKalman
from cranesense.fusion.plant import SENSORS, Sample, SensorSpec

PROCESS: dict[str, float] = {
    "wind_speed": 6.0,
    "wind_direction": 0.05,
    "rope_tension": 2e4,
    "trolley_torque": 3e4,
    "gantry_torque": 3e4,
    "hoist_torque": 3e4,
    "trolley_speed": 0.5,
    "gantry_speed": 0.5,
    "hoist_speed": 0.2,
    "rope_length": 0.2,
    "lateral_offset": 1e-3,
    "rail_gap_FL": 0.5e-3,
    "rail_gap_FR": 0.5e-3,
    "rail_gap_RL": 0.5e-3,
    "rail_gap_RR": 0.5e-3,
    # a runaway trolley covers 0.12 m per 50 Hz step at 6 m/s: 1 m/sqrt(s) is 0.14 m per step
    "trolley_x": 1.0,
}
"""Random-walk process standard deviation per square-root second of each channel [SI/sqrt(s)]."""
SWING_ACCEL = 0.5
"""White-acceleration standard deviation of the swing model [rad/s^2 per sqrt(Hz)]."""
KEEP_ACROSS_MOVES = frozenset(
    {
        "lateral_offset",
        "rail_gap_FL",
        "rail_gap_FR",
        "rail_gap_RL",
        "rail_gap_RR",
    }
)
"""Channels whose filters carry over from one move to the next (the track does not change)."""
STUCK_AFTER = 20
SPIKE_WINDOW, SPIKE_COUNT = 50, 3
RESTART_AFTER = 10


class Channel:
    """One channel's filter and health."""

    def __init__(self, spec: SensorSpec, dt: float, gate: float) -> None:
        self.spec = spec
        self.gate = gate
        self.dead_after = max(5.0 / spec.rate, 0.5)
        r = spec.noise**2
        if spec.channel in ("theta", "phi"):
            self._cv = ConstantVelocity(dt, SWING_ACCEL**2, r)
            self._kf = None
        else:
            self._cv = None
            self._kf = ScalarKalman(
                PROCESS[spec.channel] ** 2 * dt, r, angle=spec.channel == "wind_direction"
            )
        self.started = False
        self.last_time = -math.inf
        self.recent: deque[float] = deque(maxlen=STUCK_AFTER)
        self.rejected: deque[bool] = deque(maxlen=SPIKE_WINDOW)
        self.in_a_row = 0
        self.accepted: list[float] = []
        self.state = "ok"

    @property
    def value(self) -> float:
        return self._cv.x if self._cv is not None else self._kf.x

    @property
    def variance(self) -> float:
        return self._cv.p00 if self._cv is not None else self._kf.p

    @property
    def usable(self) -> bool:
        """Started, and neither dead nor stuck."""
        return self.started and self.state not in ("dead", "stuck")

    def restart(self) -> None:
        """Forget the estimate (a new move): the next reading initializes it."""
        self.started = False
        self.in_a_row = 0

    def _init(self, z: float) -> None:
        (self._cv or self._kf).reset(z)
        self.started = True
        self.in_a_row = 0

    def step(self, t: float, readings: tuple[float, ...]) -> None:
        self.accepted = []
        (self._cv or self._kf).predict()
        for z in readings:
            if not math.isfinite(z):
                continue
            self.last_time = t
            self.recent.append(z)
            if (
                self.spec.noise > 0
                and len(self.recent) == STUCK_AFTER
                and (max(self.recent) == min(self.recent))
            ):
                self.state = "stuck"
                continue
            if self.state == "stuck":
                self.state = "ok"
            if not self.started:
                self._init(z)
                self.accepted.append(z)
                self.rejected.append(False)
                continue
            ok = (self._cv or self._kf).update(z, self.gate)
            self.rejected.append(not ok)
            if ok:
                self.in_a_row = 0
                self.accepted.append(z)
            else:
                self.in_a_row += 1
                if self.in_a_row >= RESTART_AFTER:
                    self._init(z)
        if t - self.last_time > self.dead_after:
            self.state = "dead"
        elif self.state == "dead":
            self.state = "ok"
        if self.state in ("ok", "spiking"):
            self.state = "spiking" if sum(self.rejected) >= SPIKE_COUNT else "ok"


class Preprocessor:
    """All channels' filters, stepped on the model clock.

    Parameters
    ----------
    rate
        Model steps per second [Hz].
    sensors
        The sensors (default :data:`~cranesense.fusion.plant.SENSORS`).
    gate
        Outlier gate in standard deviations of the innovation.
    """

    def __init__(
        self, rate: float, sensors: tuple[SensorSpec, ...] = SENSORS, gate: float = 6.0
    ) -> None:
        self.dt = 1.0 / rate
        self.channels = {s.channel: Channel(s, self.dt, gate) for s in sensors}
        self._t = -math.inf

    def step(self, sample: Sample) -> None:
        """Predict every filter to ``sample.time`` and fold in its readings."""
        if sample.new_move:
            for name, ch in self.channels.items():
                if name not in KEEP_ACROSS_MOVES:
                    ch.restart()
        for name, ch in self.channels.items():
            if ch.last_time == -math.inf:
                ch.last_time = sample.time  # the dead-sensor clock starts with the stream
            ch.step(sample.time, sample.readings.get(name, ()))
        self._t = sample.time

    def value(self, name: str) -> float:
        return self.channels[name].value

    def usable(self, name: str) -> bool:
        return self.channels[name].usable

    def flags(self) -> tuple[str, ...]:
        """``"<channel>: dead|stuck|spiking"`` for every unhealthy channel."""
        return tuple(f"{n}: {c.state}" for n, c in self.channels.items() if c.state != "ok")
