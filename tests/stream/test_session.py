"""Per-crane sessions: duplicates, reordering, late datagrams, wrap-around, the model clock."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.stream.session import Session, sequence_ahead, step_phase


def test_sequence_arithmetic_wraps():
    assert sequence_ahead(5, 3) == 2
    assert sequence_ahead(3, 5) == -2
    assert sequence_ahead(1, 2**32 - 2) == 3
    assert sequence_ahead(2**32 - 2, 1) == -3


def test_duplicates_and_late_datagrams():
    s = Session(1, window=8)
    for q in range(20):
        assert s.admit(q) is None
        s.apply(q, float(q), {"wind_speed": float(q)}, received=float(q))
    assert s.admit(19) == "duplicate"
    assert s.admit(11) == "duplicate"
    assert s.admit(2) == "late"  # more than a window behind the newest (19)


def test_reordered_sample_is_accepted_but_does_not_overwrite_newer_values():
    s = Session(1)
    for q, v in ((1, 1.0), (3, 3.0)):
        assert s.admit(q) is None
        s.apply(q, float(q), {"wind_speed": v}, received=float(q))
    assert s.admit(2) is None
    assert s.apply(2, 2.0, {"wind_speed": 2.0}, received=4.0) is False
    assert s.values["wind_speed"] == 3.0 and s.newest == 3
    assert s.age(5.0) == 1.0


def test_accepts_across_the_wrap():
    s = Session(1)
    for q in (2**32 - 2, 2**32 - 1, 0, 1):
        assert s.admit(q) is None
        assert s.apply(q, 0.0, {}, received=0.0)
    assert s.newest == 1


@pytest.mark.parametrize(("rate", "every"), [(50.0, 1), (100.0, 2), (200.0, 4)])
def test_model_steps_keep_to_the_model_clock(rate, every):
    # Unix-time stamps carry rounding: 1.8e9 s has a resolution of about 2.4e-7 s
    s = Session(1)
    t0 = 1.8e9
    due = [k for k in range(400) if s.step_due(t0 + k / rate, 1 / 50.0)]
    assert due == list(range(0, 400, every))


def test_model_clock_tolerates_jitter_and_keeps_its_phase_after_a_gap():
    s = Session(1)
    rng = np.random.default_rng(0)
    t0 = 1.8e9
    times = t0 + np.arange(200) / 100.0 + rng.normal(0.0, 0.0005, 200)
    due = [s.step_due(t, 0.02) for t in times]
    assert sum(due) == 100
    # after a gap: a step at once, then the old ticks (t0 + 0.02 k) from the first that is at
    # least 0.9 period later: 7.02 is only 0.017 s after, so 7.04
    assert s.step_due(t0 + 7.003, 0.02)
    assert not s.step_due(t0 + 7.02, 0.02)
    assert not s.step_due(t0 + 7.03, 0.02)
    assert s.step_due(t0 + 7.04, 0.02)
    assert s.step_due(t0 + 7.06, 0.02)


def test_a_sender_clock_set_back_restarts_the_model_clock():
    # the samples keep their sequence (they are the newest) but are stamped an hour earlier
    # (the PLC's clock was corrected): the model must go on stepping at its rate, not wait
    # an hour for the sensor time to come back, and keep its phase (the cranes of a station
    # whose time source steps back must not all line up)
    t0 = 1.8e9
    for phase, first in ((0.0, 0), (0.5, 1)):
        s = Session(1, phase=phase)
        assert sum(s.step_due(t0 + k / 100.0, 0.02) for k in range(100)) == 50
        back = t0 - 3600.0
        due = [k for k in range(100) if s.step_due(back + k / 100.0, 0.02)]
        assert due == list(range(first, 100, 2))
    # jitter of a few milliseconds back is not a clock set back
    s = Session(1)
    assert s.step_due(t0, 0.02)
    assert not s.clock_set_back(t0 - 0.003, 0.02)
    assert not s.step_due(t0 - 0.003, 0.02)
    assert s.step_due(t0 + 0.02, 0.02)


def test_a_clock_set_back_drops_what_was_held_from_before():
    # steps and readings queued before the set-back are stamped later than it: judged or
    # filtered after its sample they would run the model backwards in time
    t0 = 1.8e9
    s = Session(1, keep_readings=True)
    for seq, t in enumerate((t0, t0 + 0.01, t0 + 0.02)):
        s.apply(seq, t, {"wind_speed": 10.0}, 0.0)
        s.step_due(t, 0.02)
    assert [t for t, _ in s.steps] == [t0, t0 + 0.02]
    back = t0 - 3600.0
    s.apply(3, back, {"wind_speed": 5.0}, 0.0)
    assert s.clock_set_back(back, 0.02)
    assert s.step_due(back, 0.02)
    assert s.take_steps() == [(back, {"wind_speed": 5.0})]
    assert s.take_readings() == {"wind_speed": (5.0,)}
    assert s.last_step == back


def test_the_model_clock_does_not_drift_over_hours():
    # adding 0.02 s to 1.8e9 s rounds to 0.0199999809 s: summed, the ticks would slide 3.4 ms
    # an hour across the samples and, after about 2.3 h, step on an odd 100 Hz sample
    s = Session(1)
    t0 = 1.8e9
    hours = 3
    last, odd = None, 0
    for k in range(hours * 360_000):
        if s.step_due(t0 + k / 100.0, 0.02):
            odd += k % 2
            last = k
        if k % 4096 == 0:
            s.take_steps()
    assert odd == 0
    assert last == hours * 360_000 - 2


def test_phases_on_the_sample_grid_step_a_jittered_stream_evenly():
    # each tick on a nominal sample time, where the early-sample tolerance (a tenth of the
    # period) is as far from a sample as with phase 0: every interval is one period
    rng = np.random.default_rng(3)

    def intervals(phase: float, rate: float, model: float) -> set[int]:
        s = Session(1, phase=phase)
        k = np.arange(4000)
        times = 1.8e9 + k / rate + rng.normal(0.0, 0.0002, k.size)
        due = [j for j, t in zip(k.tolist(), times, strict=True) if s.step_due(t, 1 / model)]
        return set(np.diff(due).tolist())

    for rate, model in ((100.0, 50.0), (200.0, 50.0), (100.0, 25.0)):
        for ordinal in range(8):
            phase = step_phase(ordinal, rate / model)
            assert intervals(phase, rate, model) == {round(rate / model)}, (rate, ordinal)
    # off the grid (1/16 of 20 ms) the tolerance's edge is 0.75 ms from a sample: the same
    # jitter then makes some steps a sample early or late
    assert intervals(1 / 16, 100.0, 50.0) != {2}


def test_half_a_sample_early_keeps_a_jittered_stream_on_its_samples():
    # the clock starts at the first sample's stamp, here 1.5 ms late, and 0.5 ms of jitter
    # follows: with a tenth of the period (2 ms) as the early bound some ticks' samples come
    # in just beyond it and the step slips a sample; half a sample interval (5 ms) holds
    rng = np.random.default_rng(11)
    k = np.arange(20_000)
    times = 1.8e9 + k / 100.0 + rng.normal(0.0, 0.0005, k.size)
    times[0] += 0.0015

    def intervals(early):
        out = set()
        for phase in (0.0, 0.5):
            s = Session(1, phase=phase)
            due = [j for j, t in zip(k.tolist(), times, strict=True) if s.step_due(t, 0.02, early)]
            out |= set(np.diff(due).tolist())
        return out

    assert intervals(0.005) == {2}
    assert intervals(None) != {2}  # the default bound: some steps a sample off


def test_the_phases_spread_any_run_of_cranes_over_the_samples_of_a_period():
    assert [step_phase(k, 8.0) for k in range(8)] == [
        0,
        0.5,
        0.25,
        0.75,
        0.125,
        0.625,
        0.375,
        0.875,
    ]
    assert [step_phase(k) for k in range(4)] == [0, 0.5, 0, 0.5]  # 100 Hz, a 50 Hz model
    for slots in (2, 4, 8, 16):
        for start in range(9):  # any run of `slots` cranes takes every sample once
            phases = [step_phase(k, float(slots)) for k in range(start, start + slots)]
            assert sorted(phases) == [j / slots for j in range(slots)]
    # a stream no faster than the model: every sample is a step, nothing to spread
    assert {step_phase(k, r) for k in range(8) for r in (0.5, 1.0, 1.9)} == {0.0}


@pytest.mark.parametrize(("phase", "first"), [(0.0, 0), (0.5, 1), (0.25, 1), (0.75, 2)])
def test_a_phased_clock_steps_its_own_samples_of_an_aligned_stream(phase, first):
    # 100 Hz samples, a 50 Hz model: phase 1/2 takes the odd samples, where phase 0 takes the
    # even ones; 3/4 (15 ms) is within a tenth of a period of the third sample's 20 ms
    s = Session(1, phase=phase)
    t0 = 1.8e9
    due = [k for k in range(40) if s.step_due(t0 + k / 100.0, 0.02)]
    assert due == list(range(first, 40, 2))


def test_readings_are_taken_up_to_the_step_time():
    s = Session(1, keep_readings=True)
    for k, t in enumerate((0.0, 0.01, 0.02, 0.03)):
        assert s.admit(k) is None
        s.apply(k, t, {"theta": 0.1 * k, **({"wind_speed": 9.0} if k == 2 else {})}, t)
    assert s.take_readings(0.02) == {"theta": (0.0, 0.1, 0.2), "wind_speed": (9.0,)}
    assert s.take_readings() == {"theta": (0.30000000000000004,)}
    assert s.take_readings() == {}


def test_readings_are_not_kept_unless_asked():
    s = Session(1)
    s.apply(0, 0.0, {"theta": 0.1}, 0.0)
    assert s.take_readings() == {}
    assert s.values == {"theta": 0.1}
