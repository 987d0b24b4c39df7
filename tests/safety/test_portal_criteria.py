"""The portal criteria: thresholds either side, traversing is no hazard, the light crane's storm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cranesense.physics.simulation import simulate
from cranesense.safety import Operation, Verdict, assess_operation
from cranesense.safety.portal_criteria import portal_reasons
from cranesense.safety.stability import static_corner_loads
from cranesense.scenario import storm_ramp
from cranesense.spec import CORNERS, load_crane
from tests.physics.helpers import still_scenario

LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"
HOISTED = 21500.0
_LIMITS = load_crane().safety
WARN, ALARM = _LIMITS.corner_load_warning, _LIMITS.corner_load_alarm


def _columns(crane, change=None, margin=100.0, n=20, x=0.0):
    nominal = static_corner_loads(crane, x, HOISTED)
    cols = {"time": np.arange(n) * 0.1, "trolley_x": np.full(n, x)}
    for c in CORNERS:
        cols[f"gantry_load_{c}"] = np.full(n, nominal[c])
    for c, value in (change or {}).items():
        cols[f"gantry_load_{c}"][n // 2] = nominal[c] * (1.0 + value)
    cols["stability_margin"] = np.full(n, 100.0)
    cols["stability_margin"][n // 2] = margin
    return cols


def _fired(reasons):
    return {(r.criterion, r.wheel, r.verdict) for r in reasons}


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (-(WARN - 1e-3), set()),
        (-(WARN + 1e-3), {("corner_load_warning", "A2", Verdict.WARNING)}),
        (+(ALARM - 1e-3), {("corner_load_warning", "A2", Verdict.WARNING)}),
        (+(ALARM + 1e-3), {("corner_load_alarm", "A2", Verdict.DANGER)}),
        (
            -1.0,
            {
                ("corner_load_alarm", "A2", Verdict.DANGER),
                ("corner_lift_off", "A2", Verdict.DANGER),
            },
        ),
    ],
)
def test_corner_load_thresholds_either_side(crane, change, expected):
    reasons, summary = portal_reasons(_columns(crane, {"A2": change}), crane, HOISTED)
    assert _fired(reasons) == expected
    assert summary["corner_load_change_max"]["A2"] == pytest.approx(abs(change))


@pytest.mark.parametrize(
    ("margin", "expected"),
    [
        (1.12, None),
        (1.10, Verdict.WARNING),
        (1.0, Verdict.DANGER),
        (0.7, Verdict.DANGER),
    ],
)
def test_stability_margin_thresholds_either_side(crane, margin, expected):
    reasons, summary = portal_reasons(_columns(crane, margin=margin), crane, HOISTED)
    fired = [r for r in reasons if r.criterion == "stability_margin"]
    assert [r.verdict for r in fired] == ([] if expected is None else [expected])
    assert summary["stability_margin_min"] == margin


def test_load_moving_with_the_trolley_is_judged_against_its_own_static_load(crane):
    cols = _columns(crane, x=5.0)
    reasons, _ = portal_reasons(cols, crane, HOISTED)
    assert reasons == []
    # the same loads read as if the trolley stood at mid-span differ by P e / span / 2
    cols["trolley_x"][:] = 0.0
    reasons, _ = portal_reasons(cols, crane, HOISTED)
    assert {r.criterion for r in reasons} <= {"corner_load_warning"}


def test_runs_without_the_portals_channels_are_skipped(crane):
    cols = _columns(crane)
    for c in CORNERS:
        cols[f"gantry_load_{c}"] = np.full(20, np.nan)
    assert portal_reasons(cols, crane, HOISTED) == ([], {})
    del cols["gantry_load_A1"]
    assert portal_reasons(cols, crane, HOISTED) == ([], {})


def test_traversing_the_span_with_the_gate_fires_no_portal_criterion(crane):
    sc = still_scenario(
        duration=22.0,
        output_rate=20.0,
        trolley={
            "brake": False,
            "position0": -5.0,
            "torque": [[0.0, 0.0], [1.0, 9000.0], [22.0, 9000.0]],
        },
    )
    run = simulate(sc, crane)
    assert run["trolley_x"].max() - run["trolley_x"].min() > 8.0  # most of the span
    a = assess_operation(run.channels, run.nominal_wheel_load, crane, Operation.of(sc, crane))
    portal = {r.criterion for r in a.reasons} & {
        "corner_load_warning", "corner_load_alarm", "corner_lift_off", "stability_margin",
    }  # fmt: skip
    assert portal == set()
    # the swinging gate and the drive still move some load: dynamics, below the warning
    changes = a.storm["portal"]["corner_load_change_max"].values()
    assert max(changes) < crane.safety.corner_load_warning


def test_the_light_cranes_storm_is_danger_with_a_corner_lift_off():
    light = load_crane(LIGHT)
    sc = storm_ramp("trolley", 30.0, 120.0, payload_mass=0.0, output_rate=10.0)
    run = simulate(sc, light)
    a = assess_operation(run.channels, run.nominal_wheel_load, light, Operation.of(sc, light))
    assert a.verdict is Verdict.DANGER
    lifted = {r.wheel for r in a.reasons if r.criterion == "corner_lift_off"}
    assert lifted == {"A1", "A2"}  # the windward rail
    margin = next(r for r in a.reasons if r.criterion == "stability_margin")
    assert margin.verdict is Verdict.DANGER
    warn = next(
        r for r in a.reasons if r.criterion == "stability_margin" and r.verdict is Verdict.DANGER
    )
    assert warn.time >= 0.0
    assert "portal" in a.to_json()["storm"]
