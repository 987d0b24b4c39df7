"""The operators' wind alarm: two stages, switch-on and switch-off delays, load dependence."""

from __future__ import annotations

import itertools
import math

import pytest

from cranesense.advisory import WindAlarm, WindAlarmState, load_dependent_factor


def feed(alarm: WindAlarm, start: float, stop: float, speed: float, dt: float = 0.1) -> None:
    for k in range(round((stop - start) / dt)):
        alarm.update(start + k * dt, speed)


@pytest.fixture
def alarm() -> WindAlarm:
    return WindAlarm(pre_alarm=16.0, alarm=20.0, switch_on_delay=5.0, switch_off_delay=60.0)


def test_a_gust_shorter_than_the_switch_on_delay_does_not_trip(alarm):
    feed(alarm, 0.0, 10.0, 12.0)
    feed(alarm, 10.0, 14.5, 30.0)  # 4.5 s gust, delay 5 s
    assert alarm.state is WindAlarmState.NORMAL
    feed(alarm, 14.5, 30.0, 12.0)
    assert not alarm.pre_alarm and not alarm.alarm


def test_wind_held_beyond_the_delay_trips_both_stages(alarm):
    feed(alarm, 0.0, 4.9, 25.0)
    assert alarm.state is WindAlarmState.NORMAL
    feed(alarm, 4.9, 5.2, 25.0)
    assert alarm.state is WindAlarmState.ALARM
    assert alarm.alarm and alarm.pre_alarm


def test_between_the_thresholds_only_the_pre_alarm(alarm):
    feed(alarm, 0.0, 6.0, 18.0)
    assert alarm.state is WindAlarmState.PRE_ALARM
    assert alarm.pre_alarm and not alarm.alarm


def test_a_lull_shorter_than_the_switch_off_delay_does_not_clear(alarm):
    feed(alarm, 0.0, 10.0, 25.0)
    assert alarm.alarm
    feed(alarm, 10.0, 60.0, 5.0)  # 50 s lull, delay 60 s
    assert alarm.state is WindAlarmState.ALARM
    feed(alarm, 60.0, 70.0, 25.0)  # the storm is back: the lull's timer restarts
    feed(alarm, 70.0, 125.0, 5.0)
    assert alarm.alarm
    feed(alarm, 125.0, 131.0, 5.0)  # 61 s below
    assert alarm.state is WindAlarmState.NORMAL


def test_broken_or_old_samples_neither_trip_nor_clear(alarm):
    feed(alarm, 0.0, 10.0, 25.0)
    for k in range(1000):
        alarm.update(10.0 + k, math.nan)
    assert alarm.alarm
    alarm.update(5.0, 0.0)  # older than the last sample
    assert alarm.alarm


def test_factor_lowers_the_thresholds(alarm):
    for k in range(60):
        alarm.update(k * 0.1, 14.0, factor=0.6)  # alarm at 12 m/s for this load
    assert alarm.alarm


def test_thresholds_must_be_ordered():
    with pytest.raises(ValueError):
        WindAlarm(20.0, 16.0)


def test_load_dependent_limit_of_the_20_t_gate(crane):
    hoisted = crane.gate.rated_mass + crane.hoist.lifting_beam_mass
    area = 1.2 * (crane.gate.area_x + crane.hoist.lifting_beam_area_x)
    f = load_dependent_factor(hoisted, area, 1.2e-3)
    assert f == pytest.approx(math.sqrt(1.2e-3 * 21500 / (1.2 * 58.4)))
    assert 20.0 * f == pytest.approx(12.14, abs=0.01)


def test_a_larger_gate_never_raises_the_limit():
    factors = [load_dependent_factor(20000.0, a, 1.2e-3) for a in (1.0, 10.0, 20.0, 40.0, 80.0)]
    assert factors[:3] == [1.0, 1.0, 1.0]  # never above the crane's table
    assert all(b <= a for a, b in itertools.pairwise(factors))
    assert factors[-1] < factors[-2] < 1.0
