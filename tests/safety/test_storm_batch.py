"""The service's storm criteria: closed forms, thresholds either side, missing channels, state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.fusion import NominalLoads
from cranesense.safety import Verdict, storm
from cranesense.safety.storm_batch import (
    GustMeter,
    StormJudge,
    assess_storm_batch,
    disagreement,
)
from cranesense.spec import WHEELS

GATE = 20_000.0  # kg on the beam: the preset's rated gate


@pytest.fixture(scope="module")
def loaded(crane):
    """Hoisted mass with the gate, and its nominal wheel loads in WHEELS order."""
    mass = crane.hoist.lifting_beam_mass + GATE
    n = NominalLoads(crane)(mass)
    return mass, np.array([n[w] for w in WHEELS])


PARKED = {
    "trolley_torque": 0.0,
    "gantry_torque": 0.0,
    "hoist_speed": 0.0,
    "trolley_brake": 1.0,
    "gantry_brake": 1.0,
    "trolley_speed": 0.0,
    "gantry_speed": 0.0,
    "trolley_x": 0.0,
    "gantry_y": 0.0,
    "wind_speed": 0.0,
    "wind_direction": 0.0,
}


def judge(crane, loaded, rows, gust=None, stop=None, cycles=None, adhesion_factor=1.0):
    """assess_storm_batch over dicts of channel values (a missing name: not sent)."""
    mass, n0 = loaded
    names = {k for r in rows for k in r}
    channels = {k: np.array([r.get(k, np.nan) for r in rows], dtype=float) for k in names}
    return assess_storm_batch(
        crane,
        channels,
        np.tile(n0, (len(rows), 1)),
        np.full(len(rows), mass),
        np.full(len(rows), np.nan) if gust is None else np.asarray(gust, dtype=float),
        None if cycles is None else np.asarray(cycles),
        None if stop is None else np.asarray(stop),
        adhesion_factor,
        horizon=0.02,
    )


def wind_for(crane, carriage, hold, margin, mass):
    """Wind speed along the carriage's rails that gives ``hold / F = margin``."""
    area = storm.drag_area(crane, carriage, mass)
    return math.sqrt(2.0 * hold / margin / (crane.aerodynamics.air_density * area))


@pytest.mark.parametrize("braked", [True, False])
@pytest.mark.parametrize("direction", [0.0, 0.7, math.pi / 2, 2.5])
def test_brake_margins_are_the_closed_forms(crane, loaded, braked, direction):
    mass, n0 = loaded
    row = {
        **PARKED,
        "wind_speed": 21.0,
        "wind_direction": direction,
        "trolley_brake": float(braked),
        "gantry_brake": float(braked),
        "rail_clamps": 1.0,
        "storm_pin": 0.0,
    }
    (r,) = judge(crane, loaded, [row], adhesion_factor=0.55)
    for carriage, hold in (
        ("trolley", storm.trolley_hold(crane, n0, braked, 0.55)),
        ("gantry", storm.gantry_hold(crane, mass, braked, True, False, 0.55)),
    ):
        f = storm.wind_force_along(crane, carriage, 21.0, direction, mass)
        expected = storm.brake_margin(hold, f)
        got = r.indicators[f"brake_margin_{carriage}"]
        assert (
            got == pytest.approx(expected, rel=1e-9) if math.isfinite(expected) else got == expected
        )


def test_no_wind_gives_an_unbounded_margin_and_no_criterion(crane, loaded):
    (r,) = judge(crane, loaded, [PARKED])
    assert r.verdict is Verdict.SAFE and r.criteria == ()
    assert r.indicators["brake_margin_trolley"] == math.inf
    assert r.indicators["brake_margin_gantry"] == math.inf


@pytest.mark.parametrize(
    ("margin", "verdict"),
    [
        (1.25, Verdict.SAFE),
        (1.15, Verdict.WARNING),
        (1.05, Verdict.WARNING),
        (0.95, Verdict.DANGER),
    ],
)
def test_trolley_brake_margin_thresholds_either_side(crane, loaded, margin, verdict):
    mass, n0 = loaded
    hold = storm.trolley_hold(crane, n0, braked=True)
    row = {**PARKED, "wind_speed": wind_for(crane, "trolley", hold, margin, mass)}
    (r,) = judge(crane, loaded, [row])
    assert r.indicators["brake_margin_trolley"] == pytest.approx(margin)
    assert r.verdict is verdict
    assert ("brake_margin" in r.criteria) == (verdict is not Verdict.SAFE)
    if verdict is not Verdict.SAFE:
        assert any(m.startswith("trolley brake margin") for m in r.messages)


def test_gantry_margin_counts_clamps_and_pin_only_when_engaged(crane, loaded):
    mass, _ = loaded
    bare = storm.gantry_hold(crane, mass, braked=True)
    gust = wind_for(crane, "gantry", bare, 0.9, mass)
    along_rails = {**PARKED, "wind_speed": gust, "wind_direction": math.pi / 2}
    rows = [along_rails, {**along_rails, "rail_clamps": 1.0}, {**along_rails, "rail_clamps": 0.0}]
    bare_r, clamped, released = judge(crane, loaded, rows)
    assert bare_r.verdict is Verdict.DANGER and "brake_margin" in bare_r.criteria
    assert released.indicators["brake_margin_gantry"] == pytest.approx(0.9)
    assert clamped.indicators["brake_margin_gantry"] > bare_r.indicators["brake_margin_gantry"]


@pytest.mark.parametrize(
    ("speed", "braked", "fires"),
    [(0.015, 1.0, False), (0.025, 1.0, True), (0.54, 0.0, False), (0.56, 0.0, True)],
)
def test_runaway_either_side(crane, loaded, speed, braked, fires):
    # the trolley's rated speed is 0.5 m/s: 0.55 is the 10% overspeed
    assert crane.trolley.max_speed == 0.5
    row = {**PARKED, "trolley_speed": -speed, "trolley_brake": braked, "trolley_torque": 1.0}
    (r,) = judge(crane, loaded, [row])
    assert ("runaway" in r.criteria) == fires
    if fires:
        assert r.verdict is Verdict.DANGER
        assert r.runaway == (("trolley", -speed),)
        assert any(m.startswith(f"trolley runaway: {-speed:+.2f} m/s") for m in r.messages)


def test_gantry_runaway_while_braked_names_the_gantry(crane, loaded):
    (r,) = judge(crane, loaded, [{**PARKED, "gantry_speed": 0.3}])
    assert r.verdict is Verdict.DANGER and r.runaway == (("gantry", 0.3),)
    assert "gantry runaway: +0.30 m/s with its brake applied" in r.messages


@pytest.mark.parametrize(
    ("x", "speed", "fires"),
    [
        (5.99, 0.45, False),  # at the end, below the buffer's rated speed
        (5.99, 0.6, True),  # reaching the end above it
        (5.9, 0.6, False),  # more than a step away
        (-5.99, -0.6, True),  # the other end
        (6.09, 0.0, False),  # in the buffer, within its stroke
        (6.11, 0.0, True),  # beyond the stroke
    ],
)
def test_buffer_impact_either_side(crane, loaded, x, speed, fires):
    tr = crane.trolley
    assert tr.travel_range == (-6.0, 6.0) and tr.buffer.rated_speed == 0.5
    assert tr.buffer.stroke == pytest.approx(0.1)
    row = {**PARKED, "trolley_brake": 0.0, "trolley_x": x, "trolley_speed": speed}
    (r,) = judge(crane, loaded, [row])
    assert ("buffer_impact" in r.criteria) == fires
    if fires:
        assert r.verdict is Verdict.DANGER


def test_wind_limit_only_while_working_and_either_side_of_the_limits(crane, loaded):
    mass, _ = loaded
    pre, alarm = storm.wind_limits(crane, mass)
    working = {**PARKED, "hoist_speed": 0.1}
    gusts = [pre - 0.1, pre + 0.1, alarm + 0.1, alarm + 0.1]
    rows = [working, working, working, PARKED]
    below, over_pre, over_alarm, parked = judge(crane, loaded, rows, gust=gusts)
    assert below.verdict is Verdict.SAFE
    assert over_pre.verdict is Verdict.WARNING and over_pre.criteria == ("wind_limit",)
    assert over_alarm.verdict is Verdict.DANGER and over_alarm.criteria == ("wind_limit",)
    assert parked.verdict is Verdict.SAFE  # parked, brakes on: not working
    assert over_alarm.indicators["gust_alarm"] == pytest.approx(alarm)
    # a released brake is working too
    (released,) = judge(crane, loaded, [{**PARKED, "gantry_brake": 0.0}], gust=[alarm + 0.1])
    assert released.verdict is Verdict.DANGER


def test_never_safe_while_the_advisor_says_stop(crane, loaded):
    safe, stop = judge(crane, loaded, [PARKED, PARKED], stop=[False, True])
    assert safe.verdict is Verdict.SAFE
    assert stop.verdict is Verdict.WARNING and stop.criteria == ("wind_limit",)


def test_a_measured_rail_gap_is_lift_off_whatever_the_estimate(crane, loaded):
    tol = crane.safety.rail_gap_tolerance
    rows = [{**PARKED, "rail_gap_RR": 0.9 * tol}, {**PARKED, "rail_gap_RR": 1.5 * tol}]
    on_rail, lifted = judge(crane, loaded, rows)  # the estimate: nominal loads on every wheel
    assert on_rail.verdict is Verdict.SAFE
    assert lifted.verdict is Verdict.DANGER and lifted.criteria == ("lift_off",)
    assert lifted.messages[0].startswith("RR wheel measured off its rail")


def test_missing_channels_skip_the_criteria(crane, loaded):
    # only a speed far beyond the rated: runaway by overspeed needs nothing else
    nothing, fast = judge(crane, loaded, [{}, {"trolley_speed": 2.0}], gust=[np.nan, np.nan])
    assert nothing.verdict is Verdict.SAFE and nothing.indicators == {}
    assert fast.criteria == ("runaway",)
    # no brake channel: no margin and no braked-while-moving, whatever the wind
    row = {k: v for k, v in PARKED.items() if k != "trolley_brake"}
    (r,) = judge(crane, loaded, [{**row, "wind_speed": 60.0, "trolley_speed": 0.1}])
    assert "brake_margin_trolley" not in r.indicators and "runaway" not in r.criteria


def test_disagreement_needs_consecutive_cycles(crane, loaded):
    mass, n0 = loaded
    tol = crane.safety.rail_gap_tolerance
    judge_ = StormJudge(crane)
    lifted_gap = {**PARKED, "rail_gap_RR": 2 * tol}
    steps = [lifted_gap, lifted_gap, PARKED, lifted_gap, lifted_gap, lifted_gap]
    seen = []
    for k, row in enumerate(steps):
        (r,) = judge_.judge([1], [0.02 * k], [row], n0[None, :], [mass], n0[None, :])
        seen.append("model_disagrees" in r.criteria)
    assert crane.safety.disagreement_cycles == 3
    assert seen == [False, False, False, False, False, True]
    assert r.verdict is Verdict.DANGER  # the gap's lift-off
    judge_.forget(1)
    (r,) = judge_.judge([1], [1.0], [lifted_gap], n0[None, :], [mass], n0[None, :])
    assert "model_disagrees" not in r.criteria


def test_load_cells_disagree_beyond_their_tolerance(crane, loaded):
    _, n0 = loaded
    tol = crane.safety.wheel_load_tolerance
    cells = np.array([n0[0] * (1 + 0.9 * tol), n0[0] * (1 + 1.1 * tol), np.nan])
    est = np.tile(n0, (3, 1))
    out = disagreement({"load_cell_FL": cells}, est, est, crane)
    assert out.tolist() == [False, True, False]


def test_gust_is_the_running_mean_over_the_window():
    meter = GustMeter(3.0)
    assert math.isnan(meter.add(1, 0.0, math.nan))
    for k in range(25):  # 10 m/s for 3 s at 8 Hz (times exact in binary)
        meter.add(1, 0.125 * k, 10.0)
    g = [meter.add(1, 3.0 + 0.125 * k, 40.0) for k in range(1, 26)]
    assert g[0] == pytest.approx((24 * 10.0 + 40.0) / 25)  # the reading at 0 has left
    assert g[-1] == pytest.approx(40.0)
    assert meter.add(2, 0.0, 5.0) == 5.0  # each crane its own
