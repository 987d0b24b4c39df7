"""Per-crane operating advice for the real-time service.

``Advisor.update(crane_id, measured, now)`` takes every sample: the wind alarm sees each one,
the crane's last minute of wind is kept, and at most once per ``refresh`` seconds a new
:class:`Advice` comes back (else None); the first at once, the second up to one period later
on a phase of its own. The torque and speed limits come from the precomputed
:class:`~cranesense.advisory.table.AdviceTable` (the look-ahead on a grid; a look-ahead per crane
and second would cost about a core per crane). Speeds m/s, torques N*m, masses kg, times s,
angles rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from cranesense.advisory.table import AdviceTable, Lookup, table_for
from cranesense.advisory.wind_alarm import WindAlarm, WindAlarmState
from cranesense.safety.storm import gate_hoisted, load_dependent_factor, load_wind_area
from cranesense.spec import CraneSpec

GUST_SECONDS = 3.0
"""Running-mean length of the reported gust (crane practice: 3-second gusts)."""


@dataclass(frozen=True)
class Advice:
    """How hard one crane may drive now.

    ``max_*`` are zero when ``stop_recommended``; ``envelope_*`` keep what the physics alone
    allows (for the move to the parking position). ``wind_limits`` are the pre-alarm and alarm
    thresholds after the load-dependent reduction.
    """

    crane_id: int
    time: float
    max_trolley_torque: float
    max_gantry_torque: float
    max_speed: float
    stop_recommended: bool
    reasons: tuple[str, ...]
    wind_alarm: WindAlarmState
    wind_mean: float
    wind_gust: float
    gust_intensity: float
    wind_direction: float
    payload_mass: float
    wind_limits: tuple[float, float]
    envelope_trolley_torque: float
    envelope_gantry_torque: float
    envelope_speed: float
    method: str = "table"

    def to_json(self) -> dict:
        """Plain JSON types; non-finite numbers become None."""
        return {
            "crane_id": self.crane_id,
            "time": _num(self.time),
            "max_trolley_torque": _num(self.max_trolley_torque),
            "max_gantry_torque": _num(self.max_gantry_torque),
            "max_speed": _num(self.max_speed),
            "stop_recommended": self.stop_recommended,
            "reasons": list(self.reasons),
            "wind_alarm": self.wind_alarm.value,
            "wind_mean": _num(self.wind_mean),
            "wind_gust": _num(self.wind_gust),
            "gust_intensity": _num(self.gust_intensity),
            "wind_direction": _num(self.wind_direction),
            "payload_mass": _num(self.payload_mass),
            "wind_limits": {"pre_alarm": self.wind_limits[0], "alarm": self.wind_limits[1]},
            "envelope": {
                "max_trolley_torque": _num(self.envelope_trolley_torque),
                "max_gantry_torque": _num(self.envelope_gantry_torque),
                "max_speed": _num(self.envelope_speed),
            },
            "method": self.method,
        }


class _Wind:
    """A crane's wind history: time, speed and the direction's cosine and sine per sample.

    Rows are appended at the end and dropped from the start of one array, which is compacted
    when full, so the statistics read contiguous views instead of copying a minute of
    samples at every refresh.
    """

    def __init__(self, capacity: int = 1024) -> None:
        self._rows = np.empty((capacity, 4))
        self._start = 0
        self._end = 0
        # appended rows wait in a list until the statistics read them (once per refresh):
        # one row into a numpy array costs microseconds, at every crane's model step
        self._new: list[tuple[float, float, float, float]] = []
        self.newest_time = -math.inf
        """Time of the newest sample [s] (-inf before the first)."""

    def __len__(self) -> int:
        return self._end - self._start + len(self._new)

    def append(self, t: float, speed: float, direction: float) -> None:
        self._new.append((t, speed, math.cos(direction), math.sin(direction)))
        self.newest_time = t

    def _settle(self) -> None:
        new = self._new
        if not new:
            return
        k = len(new)
        if self._end + k > self._rows.shape[0]:
            live = self._rows[self._start : self._end]
            size = self._rows.shape[0]
            while len(live) + k > size // 2:
                size *= 2
            grown = np.empty((size, 4)) if size != self._rows.shape[0] else self._rows
            grown[: len(live)] = live.copy()
            self._rows = grown
            self._start, self._end = 0, len(live)
        self._rows[self._end : self._end + k] = new
        self._end += k
        self._new = []

    def drop_before(self, t: float) -> None:
        self._settle()
        live = self._rows[self._start : self._end, 0]
        self._start += int(np.searchsorted(live, t, side="left"))

    def view(self) -> np.ndarray:
        """``(n, 4)`` rows of time, speed, cos and sin of the direction, oldest first."""
        self._settle()
        return self._rows[self._start : self._end]


@dataclass
class _Crane:
    alarm: WindAlarm
    wind: _Wind = field(default_factory=_Wind)
    last: float = -math.inf
    hoisted: float = math.nan
    factor: float = 1.0
    advice: Advice | None = None


class Advisor:
    """Advice for every crane of one type.

    Parameters
    ----------
    crane
        The crane; thresholds from its ``[advisory]`` group.
    table
        Precomputed look-ahead advice; default the shipped one (or built, minutes), loaded
        when first needed.
    """

    def __init__(self, crane: CraneSpec, table: AdviceTable | None = None) -> None:
        self.crane = crane
        self.settings = crane.advisory
        self._table = table
        self._cranes: dict[int, _Crane] = {}

    @property
    def table(self) -> AdviceTable:
        """The advice table, loaded (or built) on first use."""
        if self._table is None:
            self._table = table_for(self.crane)
        return self._table

    def update(self, crane_id: int, measured: Mapping[str, float], now: float) -> Advice | None:
        """Take one crane's latest measured channels at sensor time ``now``.

        Uses ``wind_speed``, ``wind_direction`` and ``payload_mass`` (hoisted, beam included).
        Returns a new :class:`Advice` at most once per ``refresh`` seconds, else None.
        """
        st = self._cranes.get(crane_id)
        if st is None:
            st = self._cranes[crane_id] = _Crane(WindAlarm.from_spec(self.settings))
        hoisted = float(measured.get("payload_mass", self.crane.hoist.lifting_beam_mass))
        if hoisted != st.hoisted:  # the load pin's reading changes with the load only
            st.hoisted, st.factor = hoisted, self.wind_factor(hoisted)
        factor = st.factor
        wind = float(measured.get("wind_speed", math.nan))
        direction = float(measured.get("wind_direction", 0.0))
        st.alarm.update(now, wind, factor)
        w = st.wind
        if math.isfinite(wind) and math.isfinite(now) and now >= w.newest_time:
            w.append(now, abs(wind), direction)
        if now - st.last < self.settings.refresh:
            return None
        # after a crane's first advice its refreshes take their own phase of the period, so
        # cranes that start together (a control room coming up) do not all refresh in one step
        st.last = now + (_phase(crane_id) * self.settings.refresh if st.advice is None else 0.0)
        st.advice = self._advise(crane_id, st, hoisted, factor, now)
        return st.advice

    def advice(self, crane_id: int) -> Advice | None:
        """The last advice issued for a crane."""
        st = self._cranes.get(crane_id)
        return None if st is None else st.advice

    def forget(self, crane_id: int) -> None:
        """Drop a crane's wind history and alarm (e.g. when its data go stale)."""
        self._cranes.pop(crane_id, None)

    def wind_factor(self, hoisted_mass: float, area_ratio: float = 1.0) -> float:
        """Load-dependent reduction of the wind thresholds for this hoisted mass.

        ``area_ratio`` scales the crane's gate area (a different gate on the beam).
        """
        area = load_wind_area(self.crane, hoisted_mass, area_ratio)
        return load_dependent_factor(hoisted_mass, area, self.settings.reference_area_per_mass)

    def _gate_mass(self, hoisted: float) -> float:
        # a load pin reads the beam with noise: a gate hangs above 5% of the rated one
        gate = hoisted - self.crane.hoist.lifting_beam_mass
        return gate if gate_hoisted(self.crane, hoisted) else 0.0

    def _advise(
        self, crane_id: int, st: _Crane, hoisted: float, factor: float, now: float
    ) -> Advice:
        st.wind.drop_before(now - self.settings.window)
        if not len(st.wind):
            limits = (self.settings.pre_alarm_wind * factor, self.settings.alarm_wind * factor)
            return Advice(
                crane_id, now, 0.0, 0.0, 0.0, True, ("no wind measurement",), st.alarm.state,
                math.nan, math.nan, math.nan, math.nan, hoisted, limits, 0.0, 0.0, 0.0,
            )  # fmt: skip
        # the horizon's recent mean too, so that a rising storm is not averaged away
        mean, recent, std, cos, sin, gust = _statistics(
            st.wind.view(), now - self.settings.horizon, GUST_SECONDS
        )
        intensity = std / mean if mean > 1.0 else 0.0
        direction = math.atan2(sin, cos)
        return self.decide(
            crane_id, now, st.alarm.state, mean, max(mean, recent), intensity, gust,
            direction, hoisted,
        )  # fmt: skip

    def advise_steady(
        self,
        wind_speed: float,
        intensity: float,
        direction: float,
        hoisted_mass: float,
        env: Lookup | None = None,
        method: str = "table",
        area_ratio: float = 1.0,
    ) -> Advice:
        """The advice after a steady wind of this mean and gustiness (the command line's).

        The alarm stage is the one the steady mean exceeds (its delays have long passed);
        ``area_ratio`` is the gate's wind area over the crane's gate.
        """
        factor = self.wind_factor(hoisted_mass, area_ratio)
        s = self.settings
        alarm = WindAlarmState.NORMAL
        if wind_speed > s.alarm_wind * factor:
            alarm = WindAlarmState.ALARM
        elif wind_speed > s.pre_alarm_wind * factor:
            alarm = WindAlarmState.PRE_ALARM
        return self.decide(
            0, 0.0, alarm, wind_speed, wind_speed, intensity, wind_speed, direction,
            hoisted_mass, env, method, area_ratio,
        )  # fmt: skip

    def decide(
        self,
        crane_id: int,
        now: float,
        alarm: WindAlarmState,
        mean: float,
        wind: float,
        intensity: float,
        gust: float,
        direction: float,
        hoisted: float,
        env: Lookup | None = None,
        method: str = "table",
        area_ratio: float = 1.0,
    ) -> Advice:
        """Combine the alarm and the envelope (``env``, default the table at ``wind``)."""
        factor = self.wind_factor(hoisted, area_ratio)
        s = self.settings
        limits = (s.pre_alarm_wind * factor, s.alarm_wind * factor)
        if env is None:
            gate = self._gate_mass(hoisted)
            env = self.table.lookup(wind, intensity, direction, gate, area_ratio if gate else 1.0)
        reasons: list[str] = []
        if alarm is WindAlarmState.ALARM:
            load = f", load-dependent: {factor:.2f} x {s.alarm_wind:g} m/s" if factor < 1 else ""
            reasons.append(
                f"wind alarm: wind above {limits[1]:.1f} m/s for {s.switch_on_delay:g} s{load}"
            )
        elif alarm is WindAlarmState.PRE_ALARM:
            reasons.append(f"wind pre-alarm: wind above {limits[0]:.1f} m/s")
        if env.beyond is not None:
            reasons.append(f"no advice: {env.beyond}")
        elif not env.safe_at_rest:
            reasons.append(
                "look-ahead: a safety indicator leaves its WARNING limit even at rest "
                f"(mean wind {wind:.1f} m/s, gusts {intensity:.0%})"
            )
        elif env.max_trolley_torque <= 0.0 or env.max_gantry_torque <= 0.0:
            reasons.append("look-ahead: no drive torque keeps the indicators inside the limits")
        elif env.max_speed <= 0.0:
            reasons.append("look-ahead: no travel speed from which a stop keeps them inside")
        stop = (
            alarm is WindAlarmState.ALARM
            or env.beyond is not None
            or not env.safe_at_rest
            or min(env.max_trolley_torque, env.max_gantry_torque, env.max_speed) <= 0.0
        )
        return Advice(
            crane_id=crane_id,
            time=now,
            max_trolley_torque=0.0 if stop else env.max_trolley_torque,
            max_gantry_torque=0.0 if stop else env.max_gantry_torque,
            max_speed=0.0 if stop else env.max_speed,
            stop_recommended=stop,
            reasons=tuple(reasons),
            wind_alarm=alarm,
            wind_mean=mean,
            wind_gust=gust,
            gust_intensity=intensity,
            wind_direction=direction,
            payload_mass=hoisted,
            wind_limits=limits,
            envelope_trolley_torque=env.max_trolley_torque,
            envelope_gantry_torque=env.max_gantry_torque,
            envelope_speed=env.max_speed,
            method=method,
        )


@njit(cache=True)
def _statistics(rows, recent_from, gust_seconds):
    """Mean speed, mean since ``recent_from`` [s] (NaN if no sample is that late), standard
    deviation, mean cosine and sine of the direction, and the highest ``gust_seconds``
    running mean of a wind history's rows (time, speed, cos, sin), in a few passes: every
    crane refreshes once a second, where a dozen numpy calls on its minute each cost more."""
    n = rows.shape[0]
    total = cos = sin = 0.0
    for i in range(n):
        total += rows[i, 1]
        cos += rows[i, 2]
        sin += rows[i, 3]
    mean = total / n
    square = recent = 0.0
    k = n
    for i in range(n):
        d = rows[i, 1] - mean
        square += d * d
        if k == n and rows[i, 0] >= recent_from:
            k = i
    for i in range(k, n):
        recent += rows[i, 1]
    # the running means from a cumulative sum, each window from its first sample in range
    csum = np.empty(n + 1)
    csum[0] = 0.0
    for i in range(n):
        csum[i + 1] = csum[i] + rows[i, 1]
    gust = -np.inf
    j = 0
    for i in range(n):
        while rows[j, 0] < rows[i, 0] - gust_seconds:
            j += 1
        g = (csum[i + 1] - csum[j]) / (i + 1 - j)
        if g > gust:
            gust = g
    recent = recent / (n - k) if k < n else np.nan  # nothing that recent: the mean stands
    return mean, recent, np.sqrt(square / n), cos / n, sin / n, gust


def _phase(crane_id: int) -> float:
    """A crane's refresh phase in [0, 1): golden-ratio steps, 0 for crane 1."""
    return ((crane_id - 1) * 0.6180339887498949) % 1.0


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
