"""The Table 3 criteria on single samples and on runs."""

import math

import numpy as np
import pytest

from cranesense.safety import Verdict, assess_frame, assess_run, assess_sample
from cranesense.spec import WHEELS, load_crane

from .conftest import N0, loads_with


def keys(a):
    return {(r.criterion, r.wheel) for r in a.reasons}


# ---------------------------------------------------------------- single samples


def test_nominal_state_is_safe(limits, nominal):
    a = assess_sample(loads_with(), 0.0, 0.0, nominal, limits)
    assert a.verdict is Verdict.SAFE
    assert a.reasons == ()
    assert a.time is None
    assert a.wheel_load_change == dict.fromkeys(WHEELS, 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_wheel_load_thresholds(limits, nominal, sign):
    w, a_ = limits.wheel_load_warning, limits.wheel_load_alarm
    below = assess_sample(loads_with(FR=sign * (w - 1e-4)), 0.0, 0.0, nominal, limits)
    assert below.verdict is Verdict.SAFE

    at_warning = assess_sample(loads_with(FR=sign * w), 0.0, 0.0, nominal, limits)
    assert at_warning.verdict is Verdict.WARNING
    assert keys(at_warning) == {("wheel_load_warning", "FR")}
    (r,) = at_warning.reasons
    assert r.value == pytest.approx(w) and r.limit == w and r.verdict is Verdict.WARNING
    assert at_warning.wheel_load_change["FR"] == pytest.approx(sign * w)

    below_alarm = assess_sample(loads_with(FR=sign * (a_ - 1e-4)), 0.0, 0.0, nominal, limits)
    assert below_alarm.verdict is Verdict.WARNING

    at_alarm = assess_sample(loads_with(FR=sign * a_), 0.0, 0.0, nominal, limits)
    assert at_alarm.verdict is Verdict.DANGER
    assert keys(at_alarm) == {("wheel_load_alarm", "FR")}  # the alarm only, no warning
    assert at_alarm.reasons[0].limit == a_


def test_real_preset_thresholds(limits, nominal):
    # the paper's Table 3 values, as shipped in the preset
    assert (limits.wheel_load_warning, limits.wheel_load_alarm) == (0.10, 0.20)
    verdicts = [
        assess_sample(loads_with(RR=-c), 0.0, 0.0, nominal, limits).verdict
        for c in (0.0999, 0.1, 0.2)
    ]
    assert verdicts == [Verdict.SAFE, Verdict.WARNING, Verdict.DANGER]


def test_alarm_message():
    n0 = dict.fromkeys(WHEELS, 79_973.0)
    loads = dict(n0, FR=79_973.0 * (1 - 0.234))
    a = assess_sample(loads, 0.0, 0.0, n0, load_crane().safety)
    (r,) = a.reasons
    assert r.message == "FR wheel load -23.4% vs nominal 79,973 N (alarm at 20%)"


def test_lateral_offset_limit(limits, nominal):
    lim = limits.lateral_offset_limit
    assert assess_sample(loads_with(), lim, 0.0, nominal, limits).verdict is Verdict.SAFE
    assert assess_sample(loads_with(), -lim, 0.0, nominal, limits).verdict is Verdict.SAFE
    for x in (lim * 1.0001, -lim * 1.0001):
        a = assess_sample(loads_with(), x, 0.0, nominal, limits)
        assert a.verdict is Verdict.DANGER
        assert keys(a) == {("lateral_offset", None)}
        assert a.reasons[0].value == pytest.approx(abs(x))
        assert a.lateral_offset == x
        assert a.lateral_offset_max == pytest.approx(abs(x))


def test_vertical_lift_tolerance(limits, nominal):
    tol = limits.vertical_lift_tolerance
    assert assess_sample(loads_with(), 0.0, tol, nominal, limits).verdict is Verdict.SAFE
    assert assess_sample(loads_with(), 0.0, -1.0, nominal, limits).verdict is Verdict.SAFE
    a = assess_sample(loads_with(), 0.0, tol * 1.0001, nominal, limits)
    assert a.verdict is Verdict.DANGER
    assert keys(a) == {("vertical_lift", None)}
    assert a.reasons[0].limit == tol


def test_lift_off_at_exactly_zero(limits, nominal):
    a = assess_sample(loads_with(RL=-1.0), 0.0, 0.0, nominal, limits)
    assert a.wheel_loads["RL"] == 0.0
    assert a.verdict is Verdict.DANGER
    assert keys(a) == {("lift_off", "RL"), ("wheel_load_alarm", "RL")}
    lift = next(r for r in a.reasons if r.criterion == "lift_off")
    assert lift.value == 0.0 and lift.verdict is Verdict.DANGER
    assert lift.message == "RL wheel lifted off the rail (load 0 N)"
    # a wheel that still carries 1 N has not lifted off (but alarms)
    b = assess_sample(dict(loads_with(), RL=1.0), 0.0, 0.0, nominal, limits)
    assert keys(b) == {("wheel_load_alarm", "RL")}


def test_several_criteria_all_listed(limits, nominal):
    loads = loads_with(FL=0.12, FR=0.25, RL=-1.0)
    a = assess_sample(loads, -0.02, 0.001, nominal, limits)
    assert a.verdict is Verdict.DANGER
    assert keys(a) == {
        ("wheel_load_warning", "FL"),
        ("wheel_load_alarm", "FR"),
        ("wheel_load_alarm", "RL"),
        ("lift_off", "RL"),
        ("lateral_offset", None),
        ("vertical_lift", None),
    }
    # most severe first; the warning last
    assert a.reasons[-1].criterion == "wheel_load_warning"
    assert [r.verdict for r in a.reasons[:-1]] == [Verdict.DANGER] * 5


@pytest.mark.parametrize(
    ("loads", "lateral", "vertical", "wheel"),
    [
        (dict(loads_with(), FL=math.nan), 0.0, 0.0, "FL"),
        (dict(loads_with(), RR=math.inf), 0.0, 0.0, "RR"),
        (loads_with(), math.nan, 0.0, None),
        (loads_with(), 0.0, -math.inf, None),
    ],
)
def test_nan_or_inf_is_unknown(limits, nominal, loads, lateral, vertical, wheel):
    a = assess_sample(loads, lateral, vertical, nominal, limits)
    assert a.verdict is Verdict.UNKNOWN
    assert keys(a) == {("invalid_data", wheel)}
    assert a.reasons[0].verdict is Verdict.UNKNOWN


def test_nan_with_danger_is_still_unknown_and_lists_both(limits, nominal):
    loads = dict(loads_with(RL=-1.0), FL=math.nan)
    a = assess_sample(loads, 0.0, 0.0, nominal, limits)
    assert a.verdict is Verdict.UNKNOWN
    assert {("invalid_data", "FL"), ("lift_off", "RL")} <= keys(a)


@pytest.mark.parametrize("bad", [0.0, -5.0, math.nan])
def test_non_positive_nominal_is_unknown(limits, nominal, bad):
    a = assess_sample(loads_with(), 0.0, 0.0, dict(nominal, FR=bad), limits)
    assert a.verdict is Verdict.UNKNOWN
    assert ("invalid_data", "FR") in keys(a)
    assert "nominal load of FR" in a.reasons[0].message
    assert math.isnan(a.wheel_load_change["FR"])


def test_thresholds_come_from_the_spec(limits, nominal):
    modified = (
        load_crane()
        .with_values(safety={"wheel_load_warning": 0.05, "wheel_load_alarm": 0.3})
        .safety
    )
    small, large = loads_with(FL=0.07), loads_with(FL=-0.25)
    assert assess_sample(small, 0.0, 0.0, nominal, limits).verdict is Verdict.SAFE
    assert assess_sample(small, 0.0, 0.0, nominal, modified).verdict is Verdict.WARNING
    assert assess_sample(large, 0.0, 0.0, nominal, limits).verdict is Verdict.DANGER
    b = assess_sample(large, 0.0, 0.0, nominal, modified)
    assert b.verdict is Verdict.WARNING
    assert b.reasons[0].limit == 0.05
    assert "warning at 5%" in b.reasons[0].message


def test_other_limits_come_from_the_spec(nominal):
    modified = (
        load_crane()
        .with_values(safety={"lateral_offset_limit": 0.05, "vertical_lift_tolerance": 0.002})
        .safety
    )
    a = assess_sample(loads_with(), 0.03, 0.001, nominal, modified)
    assert a.verdict is Verdict.SAFE
    assert assess_sample(loads_with(), 0.03, 0.001, nominal, load_crane().safety).verdict is (
        Verdict.DANGER
    )


@pytest.mark.parametrize(
    ("loads", "nominal_change", "match"),
    [
        ({"FL": N0, "FR": N0, "RL": N0}, {}, "RR"),
        (dict(loads_with(), XX=N0), {}, "XX"),
        (loads_with(), {"drop": "RL"}, "RL"),
    ],
)
def test_sample_bad_input_raises(limits, nominal, loads, nominal_change, match):
    if "drop" in nominal_change:
        del nominal[nominal_change["drop"]]
    with pytest.raises(ValueError, match=match):
        assess_sample(loads, 0.0, 0.0, nominal, limits)


def test_sample_rejects_arrays(limits, nominal):
    with pytest.raises(ValueError, match="lateral_offset"):
        assess_sample(loads_with(), np.zeros(3), 0.0, nominal, limits)


# ---------------------------------------------------------------- runs


def make_run(n: int = 10_001):
    t = np.linspace(0.0, 10.0, n)
    rng = np.random.default_rng(0)
    loads = {w: N0 * (1 + 0.01 * rng.standard_normal(n)) for w in WHEELS}
    lateral = 0.001 * np.sin(t)
    vertical = np.zeros(n)
    return t, loads, lateral, vertical


def test_run_worst_moment_in_the_middle(limits, nominal):
    t, loads, lateral, vertical = make_run()
    k = 5_000
    loads["FL"][2_000] = N0 * 1.15  # an early warning
    loads["RL"][k] = 0.0  # lift-off in the middle
    loads["FR"][k] = N0 * 1.3
    lateral[k] = 0.012
    lateral[8_000] = -0.02  # a larger offset later, but all wheels on the rail
    vertical[9_000] = 0.0007
    a = assess_run(t, loads, lateral, vertical, nominal, limits)

    assert a.verdict is Verdict.DANGER
    assert a.time == t[k]
    assert a.wheel_loads == {w: loads[w][k] for w in WHEELS}
    assert a.wheel_loads["RL"] == 0.0
    assert a.wheel_load_change["RL"] == -1.0
    assert a.wheel_load_change["FR"] == pytest.approx(0.3)
    assert a.lateral_offset == 0.012
    assert a.vertical_lift == 0.0

    assert keys(a) == {
        ("lift_off", "RL"),
        ("wheel_load_alarm", "RL"),
        ("wheel_load_alarm", "FR"),
        ("lateral_offset", None),
        ("vertical_lift", None),
        ("wheel_load_warning", "FL"),
    }
    by_key = {(r.criterion, r.wheel): r for r in a.reasons}
    assert by_key["lift_off", "RL"].time == t[k]
    # deduplicated, keeping the most severe value and when it happened
    assert by_key["lateral_offset", None].value == pytest.approx(0.02)
    assert by_key["lateral_offset", None].time == t[8_000]
    assert by_key["wheel_load_warning", "FL"].time == t[2_000]
    assert by_key["vertical_lift", None].value == 0.0007
    assert len(a.reasons) == len(by_key)

    # run maxima
    assert a.lateral_offset_max == pytest.approx(0.02)
    assert a.vertical_lift_max == 0.0007
    assert a.wheel_load_min["RL"] == 0.0
    assert a.wheel_load_min["RR"] == pytest.approx(loads["RR"].min())
    assert a.wheel_load_change_max["RL"] == 1.0
    assert a.wheel_load_change_max["FR"] == pytest.approx(0.3)
    assert a.wheel_load_change_max["FL"] == pytest.approx(0.15)
    assert a.wheel_load_change_max["RR"] == pytest.approx(np.abs(loads["RR"] / N0 - 1).max())


def test_run_maxima_of_a_safe_run(limits, nominal):
    t, loads, lateral, vertical = make_run(1_001)
    vertical = 1e-4 * np.cos(t)
    a = assess_run(t, loads, lateral, vertical, nominal, limits)
    assert a.verdict is Verdict.SAFE and a.reasons == ()
    assert a.lateral_offset_max == pytest.approx(np.abs(lateral).max())
    assert a.vertical_lift_max == pytest.approx(1e-4)
    assert a.wheel_load_min == {w: loads[w].min() for w in WHEELS}
    # safe everywhere: the tie is broken by the lowest N/N0
    ratio = np.min([loads[w] / N0 for w in WHEELS], axis=0)
    assert a.time == t[np.argmin(ratio)]


def test_run_ties_broken_by_lateral_offset_then_earliest(limits, nominal):
    t = np.arange(5.0)
    loads = {w: np.full(5, N0) for w in WHEELS}
    lateral = np.array([0.0, 0.015, -0.03, 0.03, 0.0])
    a = assess_run(t, loads, lateral, np.zeros(5), nominal, limits)
    assert a.verdict is Verdict.DANGER
    assert a.time == 2.0 and a.lateral_offset == -0.03


def test_run_warning_then_alarm_reports_the_alarm(limits, nominal):
    t = np.arange(3.0)
    loads = {w: np.full(3, N0) for w in WHEELS}
    loads["RR"][:] = [N0 * 0.88, N0 * 0.75, N0]
    a = assess_run(t, loads, np.zeros(3), np.zeros(3), nominal, limits)
    assert keys(a) == {("wheel_load_alarm", "RR")}
    assert a.time == 1.0


def test_run_with_nan_is_unknown(limits, nominal):
    t, loads, lateral, vertical = make_run(1_001)
    loads["RL"][600] = 0.0
    lateral[300] = np.nan
    a = assess_run(t, loads, lateral, vertical, nominal, limits)
    assert a.verdict is Verdict.UNKNOWN
    assert a.time == t[300]
    assert ("invalid_data", None) in keys(a) and ("lift_off", "RL") in keys(a)
    bad = next(r for r in a.reasons if r.criterion == "invalid_data")
    assert "1 of 1001 samples" in bad.message
    assert a.lateral_offset_max == pytest.approx(np.nanmax(np.abs(lateral)))


def test_large_run(limits, nominal):
    t, loads, lateral, vertical = make_run(100_000)
    loads["FR"][77_777] = N0 * 0.7
    a = assess_run(t, loads, lateral, vertical, nominal, limits)
    assert a.verdict is Verdict.DANGER and a.time == t[77_777]


def test_frame_matches_run(limits, nominal):
    t, loads, lateral, vertical = make_run(2_001)
    loads["FL"][1_234] = 0.0
    columns = {f"wheel_load_{w}": loads[w] for w in WHEELS}
    columns |= {"time": t, "lateral_offset": lateral, "vertical_lift": vertical, "extra": t}
    a = assess_frame(columns, nominal, limits)
    assert a == assess_run(t, loads, lateral, vertical, nominal, limits)
    assert a.time == t[1_234]


def test_frame_missing_column(limits, nominal):
    t, loads, lateral, vertical = make_run(11)
    columns = {"time": t, "lateral_offset": lateral, "vertical_lift": vertical}
    columns |= {f"wheel_load_{w}": loads[w] for w in WHEELS if w != "RL"}
    with pytest.raises(ValueError, match="wheel_load_RL"):
        assess_frame(columns, nominal, limits)


def test_run_bad_shapes_raise(limits, nominal):
    t, loads, lateral, vertical = make_run(11)
    with pytest.raises(ValueError, match="lateral_offset"):
        assess_run(t, loads, lateral[:-1], vertical, nominal, limits)
    with pytest.raises(ValueError, match="vertical_lift"):
        assess_run(t, loads, lateral, vertical.reshape(1, -1), nominal, limits)
    with pytest.raises(ValueError, match=r"wheel_loads\[FR\]"):
        assess_run(t, dict(loads, FR=loads["FR"][:5]), lateral, vertical, nominal, limits)
    with pytest.raises(ValueError, match="RR"):
        assess_run(t, {w: loads[w] for w in WHEELS[:3]}, lateral, vertical, nominal, limits)
    with pytest.raises(ValueError, match="time"):
        assess_run(t[:0], {w: loads[w][:0] for w in WHEELS}, lateral[:0], vertical[:0],
                   nominal, limits)  # fmt: skip
