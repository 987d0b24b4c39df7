"""The portal criteria on measured corner loads (for the service): the same judgement as over
a run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cranesense.physics.simulation import simulate
from cranesense.safety import Verdict
from cranesense.safety.portal_live import judge_corners
from cranesense.safety.stability import static_corner_loads
from cranesense.scenario import storm_ramp
from cranesense.spec import CORNERS, load_crane

LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"


def test_static_loads_are_safe_wherever_the_trolley_stands(crane):
    for x in (-5.0, 0.0, 5.0):
        loads = static_corner_loads(crane, x, 21500.0)
        j = judge_corners(crane, loads, x, 21500.0)
        assert j.verdict is Verdict.SAFE and j.criteria == ()
        assert j.stability_margin == 100.0


def test_thresholds_and_a_missing_corner(crane):
    loads = static_corner_loads(crane, 0.0, 21500.0)
    lim = crane.safety
    between = 1.0 + 0.5 * (lim.corner_load_warning + lim.corner_load_alarm)
    j = judge_corners(crane, {**loads, "B2": loads["B2"] * between}, 0.0, 21500.0)
    assert j.criteria == ("corner_load_warning",) and j.verdict is Verdict.WARNING
    j = judge_corners(crane, {**loads, "A1": 0.0}, 0.0, 21500.0)
    assert {"corner_lift_off", "corner_load_alarm"} <= set(j.criteria)
    j = judge_corners(crane, {**loads, "A1": float("nan")}, 0.0, 21500.0)
    assert j.verdict is Verdict.SAFE and np.isnan(j.stability_margin)


def test_measured_loads_give_the_models_margin_on_a_slow_ramp():
    light = load_crane(LIGHT)
    run = simulate(storm_ramp("trolley", 30.0, 120.0, payload_mass=0.0, output_rate=5.0), light)
    hoisted = light.hoist.lifting_beam_mass
    loads = np.column_stack([run[f"gantry_load_{c}"] for c in CORNERS])
    margins = []
    for row, x in zip(loads, run["trolley_x"], strict=True):
        margins.append(
            judge_corners(light, dict(zip(CORNERS, row, strict=True)), x, hoisted).stability_margin
        )
    margins = np.array(margins)
    model = run["stability_margin"]
    moderate = (model > 1.0) & (model < 5.0)
    assert moderate.sum() > 10
    # the trolley's wind pitches its wheel loads: the model counts it against the stabilising
    # moment, the measured margin against the overturning one; both are 1 at lift-off
    np.testing.assert_allclose(margins[moderate], model[moderate], rtol=0.05)
    first = int(np.argmax(model <= 1.0))
    j = judge_corners(light, dict(zip(CORNERS, loads[first], strict=True)), 0.0, hoisted)
    assert j.verdict is Verdict.DANGER and "corner_lift_off" in j.criteria
    assert j.stability_margin == pytest.approx(1.0, abs=0.05)
