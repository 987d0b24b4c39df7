"""The per-crane advisor: refresh, wind history, alarm, stop, monotone, JSON."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from cranesense.advisory import Advice, AdviceTable, Advisor, WindAlarmState
from cranesense.advisory.table import shipped_table

GATE = 20000.0


@pytest.fixture(scope="module")
def table(crane) -> AdviceTable:
    """A table whose torque falls with the wind (as a light trolley's would)."""
    w = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
    i, d, m = np.array([0.1, 0.3]), np.radians([0.0, 90.0, 180.0]), np.array([0.0, GATE])
    shape = (w.size, i.size, d.size, m.size)
    torque = np.broadcast_to((13000.0 - 250.0 * w)[:, None, None, None], shape).copy()
    safe = np.ones(shape, bool)
    safe[-1] = False
    return AdviceTable(
        w, i, d, m, torque, 4 * torque, torque / 26000.0, safe, crane.spec_hash(), True, 1
    )


@pytest.fixture
def advisor(crane, table) -> Advisor:
    return Advisor(crane, table)


def hoisted(crane) -> float:
    return GATE + crane.hoist.lifting_beam_mass


def run(advisor, crane, speed, seconds, start=0.0, rate=10.0, cid=1) -> list[Advice]:
    out = []
    for k in range(int(seconds * rate)):
        t = start + k / rate
        a = advisor.update(
            cid, {"wind_speed": speed(t), "wind_direction": 0.0, "payload_mass": hoisted(crane)}, t
        )
        if a is not None:
            out.append(a)
    return out


def test_refreshes_once_a_second_per_crane(advisor, crane):
    got = run(advisor, crane, lambda t: 5.0, 3.0, rate=100.0)
    assert [a.time for a in got] == pytest.approx([0.0, 1.0, 2.0])
    assert run(advisor, crane, lambda t: 5.0, 0.5, start=3.0, cid=2)[0].crane_id == 2
    assert advisor.advice(1) is got[-1]


def test_cranes_started_together_refresh_on_their_own_phases(advisor, crane):
    # 20 cranes whose data begin at the same instant: each is advised at once, then every
    # second on a phase of its own, so one step never recomputes them all
    refreshed: dict[float, list[int]] = {}
    for k in range(50):
        t = k / 10.0
        for cid in range(1, 21):
            m = {"wind_speed": 5.0, "wind_direction": 0.0, "payload_mass": hoisted(crane)}
            if advisor.update(cid, m, t) is not None:
                refreshed.setdefault(t, []).append(cid)
    assert sorted(refreshed[0.0]) == list(range(1, 21))
    later = {t: c for t, c in refreshed.items() if t > 0}
    assert max(len(c) for c in later.values()) <= 5  # of 20, two per step on average
    for cid in range(1, 21):
        times = [t for t, c in sorted(refreshed.items()) if cid in c]
        assert np.all(np.diff(times) >= 1.0 - 1e-9)  # never more than once a second
        assert times[1] <= 2.0 + 1e-9  # the second advice within two periods


def test_wind_statistics_cover_exactly_the_last_window(advisor, crane):
    # 130 s at 50 Hz of a wind that rises, gusts and turns: the reported mean, gustiness,
    # 3-s gust and direction are those of the samples within the last 60 s
    rate, seconds = 50.0, 130.0
    t = np.arange(int(rate * seconds)) / rate
    speed = 8.0 + 0.05 * t + 3.0 * np.sin(0.7 * t) ** 8
    direction = 0.3 + 0.002 * t
    last = None
    for k in range(t.size):
        m = {"wind_speed": speed[k], "wind_direction": direction[k], "payload_mass": 0.0}
        last = advisor.update(1, m, t[k]) or last
    now = last.time
    inside = (t >= now - crane.advisory.window) & (t <= now)
    v, d = speed[inside], direction[inside]
    assert last.wind_mean == pytest.approx(v.mean(), rel=1e-12)
    assert last.gust_intensity == pytest.approx(v.std() / v.mean(), rel=1e-9)
    ti = t[inside]
    trailing = [v[(ti >= x - 3.0) & (ti <= x)].mean() for x in ti]  # 3-s means
    assert last.wind_gust == pytest.approx(max(trailing), rel=1e-9)
    assert last.wind_direction == pytest.approx(
        math.atan2(np.sin(d).mean(), np.cos(d).mean()), abs=1e-12
    )


def test_calm_allows_the_envelope(advisor, crane):
    a = run(advisor, crane, lambda t: 5.0, 5.0)[-1]
    assert not a.stop_recommended and a.reasons == ()
    assert a.max_trolley_torque == pytest.approx(13000.0 - 2500.0)  # upper node: 10 m/s
    assert a.wind_alarm is WindAlarmState.NORMAL
    assert a.wind_mean == pytest.approx(5.0) and a.gust_intensity == pytest.approx(0.0)


def test_paper_hazard_wind_raises_the_alarm_after_its_delay(advisor, crane):
    got = run(advisor, crane, lambda t: 27.0, 10.0)
    early = got[2]  # t = 2 s, before the 5 s switch-on delay
    assert early.wind_alarm is WindAlarmState.NORMAL and not early.stop_recommended
    last = got[-1]
    assert last.wind_alarm is WindAlarmState.ALARM
    assert last.stop_recommended
    assert last.reasons[0].startswith("wind alarm")
    assert last.max_trolley_torque == last.max_gantry_torque == last.max_speed == 0.0
    assert last.envelope_trolley_torque > 0.0  # the physics alone would allow some


def test_load_dependent_limit_with_the_20_t_gate(advisor, crane):
    pre, alarm = advisor.advise_steady(0.0, 0.1, 0.0, hoisted(crane)).wind_limits
    assert alarm == pytest.approx(20.0 * math.sqrt(1.2e-3 * 21500.0 / (1.2 * 58.4)))
    assert pre == pytest.approx(alarm * 16.0 / 20.0)
    a = advisor.advise_steady(15.0, 0.1, 0.0, hoisted(crane))
    assert a.stop_recommended and a.wind_alarm is WindAlarmState.ALARM  # 15 > 12.1 m/s


def test_a_gust_does_not_stop_but_a_rising_storm_does(advisor, crane):
    got = run(advisor, crane, lambda t: 30.0 if 20.0 <= t < 23.0 else 6.0, 30.0)
    assert not any(a.stop_recommended for a in got)
    # a storm that rose in the last 10 s counts at its recent mean, not the minute's
    storm = run(advisor, crane, lambda t: 6.0 if t < 50.0 else 25.0, 58.0, cid=3)[-1]
    assert storm.wind_mean < 10.0
    assert storm.envelope_trolley_torque <= 13000.0 - 250.0 * 30.0  # read above 20 m/s


def test_unsafe_at_rest_and_no_wind_recommend_stopping(advisor, crane):
    a = advisor.advise_steady(35.0, 0.1, 0.0, hoisted(crane))
    assert a.stop_recommended and any("even at rest" in r for r in a.reasons)
    none = advisor.update(9, {"payload_mass": hoisted(crane)}, 0.0)
    assert none.stop_recommended and none.reasons == ("no wind measurement",)


def test_more_wind_or_a_larger_gate_never_allows_more_torque(advisor, crane):
    m = hoisted(crane)
    by_wind = [advisor.advise_steady(v, 0.1, 0.3, m) for v in np.linspace(0.0, 45.0, 46)]
    torque = [a.max_trolley_torque for a in by_wind]
    assert all(b <= a for a, b in itertools.pairwise(torque))
    assert torque[0] > 0.0 and torque[-1] == 0.0
    by_area = [advisor.advise_steady(8.0, 0.1, 0.3, m, area_ratio=r) for r in (0.5, 1, 2, 4)]
    torque = [a.max_trolley_torque for a in by_area]
    limit = [a.wind_limits[1] for a in by_area]
    assert torque == sorted(torque, reverse=True) and torque[-1] < torque[0]
    assert limit == sorted(limit, reverse=True)


def test_to_json_has_the_published_fields(advisor, crane):
    a = run(advisor, crane, lambda t: 27.0, 8.0)[-1]
    data = json.loads(json.dumps(a.to_json()))
    for key in ("max_trolley_torque", "max_gantry_torque", "max_speed", "stop_recommended"):
        assert key in data
    assert data["wind_alarm"] == "alarm" and data["reasons"]
    assert data["envelope"]["max_trolley_torque"] > 0


def test_shipped_table_says_stop_at_paper_hazard(crane):
    table = shipped_table(crane)
    if table is None:
        pytest.fail("the shipped advice table does not match the preset")
    advisor = Advisor(crane, table)
    a = advisor.advise_steady(27.0, 0.1, 0.0, hoisted(crane))
    assert a.stop_recommended and a.reasons[0].startswith("wind alarm")
    calm = advisor.advise_steady(5.0, 0.1, 0.0, hoisted(crane))
    assert not calm.stop_recommended and calm.max_trolley_torque > 0.0


def test_the_minutes_statistics_are_the_closed_forms():
    # 50 s of 5 m/s then 10 s of 15 m/s at 50 Hz, from a fixed direction: a sixth at 15 m/s
    from cranesense.advisory.advisor import _statistics

    t = np.arange(3000) / 50.0
    v = np.where(t < 50.0, 5.0, 15.0)
    rows = np.column_stack([t, v, np.full(t.size, math.cos(0.4)), np.full(t.size, math.sin(0.4))])
    mean, recent, std, cos, sin, gust = _statistics(rows, 50.0, 3.0)
    assert mean == pytest.approx(5.0 + 10.0 / 6.0, rel=1e-12)
    assert recent == pytest.approx(15.0, rel=1e-12)  # the horizon holds the 15 m/s alone
    assert std == pytest.approx(10.0 * math.sqrt(5.0 / 36.0), rel=1e-9)
    assert math.atan2(sin, cos) == pytest.approx(0.4, abs=1e-12)
    assert gust == pytest.approx(15.0, rel=1e-12)  # a 3 s window wholly in the strong wind
    # nothing as recent as asked: no recent mean, and the advice falls back on the minute's
    assert math.isnan(_statistics(rows, 100.0, 3.0)[1])
