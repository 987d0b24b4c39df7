"""The operators' two-stage wind alarm: pre-alarm and alarm with switch-on and switch-off delays.

A stage switches on once the wind has stayed above its threshold for ``switch_on_delay`` and
clears once it has stayed at or below it for ``switch_off_delay``: a single gust does not trip
it and a lull does not clear it. ``factor`` scales both thresholds, for the load-dependent
limit of :func:`load_dependent_factor`. Speeds in m/s, times in s.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from cranesense.safety.storm import load_dependent_factor
from cranesense.spec.crane import Advisory

__all__ = ["WindAlarm", "WindAlarmState", "load_dependent_factor"]


class WindAlarmState(enum.StrEnum):
    """The alarm's state, highest stage on."""

    NORMAL = "normal"
    PRE_ALARM = "pre_alarm"
    ALARM = "alarm"


@dataclass
class _Stage:
    threshold: float
    on: bool = False
    since: float | None = None  # when the wind last crossed to the other side

    def update(self, t: float, beyond: bool, on_delay: float, off_delay: float) -> None:
        if beyond == self.on:
            self.since = None
            return
        if self.since is None:
            self.since = t
        if t - self.since >= (on_delay if beyond else off_delay):
            self.on, self.since = beyond, None


class WindAlarm:
    """Two-stage wind alarm, updated one wind sample at a time.

    Parameters
    ----------
    pre_alarm, alarm
        Thresholds for the reference load [m/s]; ``alarm > pre_alarm``.
    switch_on_delay, switch_off_delay
        How long the wind must stay beyond / back within a threshold [s].
    """

    def __init__(
        self,
        pre_alarm: float,
        alarm: float,
        switch_on_delay: float = 5.0,
        switch_off_delay: float = 60.0,
    ) -> None:
        if not 0.0 < pre_alarm < alarm:
            raise ValueError(f"need 0 < pre_alarm < alarm, got {pre_alarm} and {alarm}")
        if switch_on_delay < 0.0 or switch_off_delay < 0.0:
            raise ValueError("delays must be zero or positive")
        self.switch_on_delay = switch_on_delay
        self.switch_off_delay = switch_off_delay
        self._stages = (_Stage(pre_alarm), _Stage(alarm))
        self._t = -math.inf

    @classmethod
    def from_spec(cls, advisory: Advisory) -> WindAlarm:
        """The alarm a crane spec's ``[advisory]`` group describes."""
        return cls(
            advisory.pre_alarm_wind,
            advisory.alarm_wind,
            advisory.switch_on_delay,
            advisory.switch_off_delay,
        )

    def update(self, t: float, wind_speed: float, factor: float = 1.0) -> WindAlarmState:
        """Take one sample and return the state.

        Samples older than the last one, and non-finite speeds, are ignored: a dropped or
        broken anemometer reading must neither trip nor clear the alarm.
        """
        if not (math.isfinite(t) and math.isfinite(wind_speed)) or t < self._t:
            return self.state
        self._t = t
        for stage in self._stages:
            beyond = abs(wind_speed) > stage.threshold * factor
            stage.update(t, beyond, self.switch_on_delay, self.switch_off_delay)
        return self.state

    @property
    def state(self) -> WindAlarmState:
        if self._stages[1].on:
            return WindAlarmState.ALARM
        if self._stages[0].on:
            return WindAlarmState.PRE_ALARM
        return WindAlarmState.NORMAL

    @property
    def pre_alarm(self) -> bool:
        """The pre-alarm stage is on (it stays on under the alarm)."""
        return self._stages[0].on

    @property
    def alarm(self) -> bool:
        """The alarm stage is on: stop operation."""
        return self._stages[1].on

    @property
    def thresholds(self) -> tuple[float, float]:
        """Pre-alarm and alarm thresholds for the reference load [m/s]."""
        return self._stages[0].threshold, self._stages[1].threshold
