"""The portal's statics (safety/stability.py) against closed forms and against the simulated
onset of sliding and of corner lift-off on slow wind ramps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cranesense.physics.simulation import nominal_wheel_loads_for, payload_mass, simulate_batch
from cranesense.safety import stability as st
from cranesense.scenario import storm_ramp
from cranesense.spec import CORNERS, load_crane

LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"


@pytest.fixture(scope="module")
def light():
    return load_crane(LIGHT)


def test_static_corner_loads_carry_the_weight_and_shift_p_e_over_span(crane):
    g, span = crane.environment.gravity, crane.gantry.span
    hoisted = 21500.0
    weight = (crane.gantry.mass + crane.trolley.mass + hoisted) * g
    centre = st.static_corner_loads(crane, 0.0, hoisted)
    assert sum(centre.values()) == pytest.approx(weight, rel=1e-12)
    assert len(set(centre.values())) == 1
    moved = st.static_corner_loads(crane, 4.0, hoisted)
    p = (crane.trolley.mass + hoisted) * g
    assert moved["B1"] + moved["B2"] - centre["B1"] - centre["B2"] == pytest.approx(p * 4.0 / span)
    many = st.static_corner_load_array(crane, np.array([0.0, 4.0]), hoisted)
    np.testing.assert_allclose(many[1], [moved[c] for c in CORNERS], rtol=1e-12)


def test_margin_is_one_at_the_critical_wind_and_falls_as_v_squared(crane):
    v = st.overturning_wind_speed(crane, "x", 2.0, 21500.0)
    # the trolley towards rail B: a wind towards +x tips it about B, the nearer rail
    assert st.stability_margin(crane, v, "+x", 2.0, 21500.0) == pytest.approx(1.0, rel=1e-12)
    assert st.stability_margin(crane, v, "-x", 2.0, 21500.0) > 1.0
    assert st.stability_margin(crane, 2 * v, "+x", 2.0, 21500.0) == pytest.approx(0.25)
    assert math.isinf(st.stability_margin(crane, 0.0, "+y", 0.0, 21500.0))


def test_the_presets_portal_needs_winds_far_beyond_any_storm(crane):
    hoisted = 21500.0
    cw = st.critical_winds(crane, hoisted, 0.0, nominal_wheel_loads_for(crane, hoisted))
    # numbers quoted in docs/model.md
    assert cw["overturn_across_rails"] == pytest.approx(77.0, abs=0.1)
    assert cw["overturn_along_rails"] == pytest.approx(92.3, abs=0.1)
    assert cw["slide_braked"] < cw["overturn_across_rails"]
    assert cw["trolley_slide_braked"] == pytest.approx(22.3, abs=0.1)


def test_height_profile_raises_the_load_of_a_tall_crane(crane):
    power = crane.with_values(aerodynamics={"height_profile": "power"})
    hoisted = 21500.0
    flat = st.overturning_wind_speed(crane, "x", 0.0, hoisted)
    tall = st.overturning_wind_speed(power, "x", 0.0, hoisted)
    parts = st.wind_parts(power, "x", hoisted)
    assert all(p.factor > 1.0 for p in parts)  # everything is above the 10 m reference
    assert tall < flat
    # no profile: the storm module's drag area
    from cranesense.safety import storm

    assert st.sliding_drag_area(crane, "gantry", hoisted) == storm.drag_area(
        crane, "gantry", hoisted
    )


def test_a_crane_without_a_portal_is_refused(crane):
    from cranesense.spec import parse_crane
    from cranesense.spec.crane import PORTAL_FIELDS

    data = crane.values()
    for name in PORTAL_FIELDS:
        del data["gantry"][name]
    plain = parse_crane(data, source="old.toml")
    with pytest.raises(ValueError, match="has no portal"):
        st.static_corner_loads(plain, 0.0, 1500.0)


def _onset(run, name: str, fired) -> float:
    x = fired(run)
    assert x.any(), f"{name} never happened on {run.scenario.name}"
    return float(run["wind_speed"][np.argmax(x)])


def _slid(run):
    return np.abs(run["gantry_speed"]) > 0.01


def _lifted(run):
    loads = np.column_stack([run[f"gantry_load_{c}"] for c in CORNERS])
    return (loads <= 0.0).any(axis=1)


def test_stability_agrees_with_the_simulated_slide_onset(crane):
    hoisted = 21500.0
    cw = st.critical_winds(crane, hoisted, 0.0, nominal_wheel_loads_for(crane, hoisted))
    runs = simulate_batch(
        [
            storm_ramp("gantry", 60.0, 200.0, payload_mass=20000.0, output_rate=10.0),
            storm_ramp(
                "gantry", 100.0, 200.0, payload_mass=20000.0, output_rate=10.0,
                gantry={"rail_clamps": True},
            ),
        ],
        crane,
    )  # fmt: skip
    assert payload_mass(crane, runs[0].scenario) == hoisted
    assert _onset(runs[0], "slide", _slid) == pytest.approx(cw["slide_braked"], rel=0.10)
    assert _onset(runs[1], "slide", _slid) == pytest.approx(cw["slide_clamped"], rel=0.10)
    assert not _lifted(runs[0]).any()


def test_stability_agrees_with_the_simulated_lift_off_of_a_light_crane(light):
    hoisted = light.hoist.lifting_beam_mass
    cw = st.critical_winds(light, hoisted, 0.0, nominal_wheel_loads_for(light, hoisted))
    assert cw["overturn_across_rails"] < cw["trolley_slide_braked"]  # it tips first
    run = simulate_batch(
        [storm_ramp("trolley", 30.0, 200.0, payload_mass=0.0, output_rate=10.0)], light
    )[0]
    onset = _onset(run, "lift-off", _lifted)
    assert onset == pytest.approx(cw["overturn_across_rails"], rel=0.10)
    # the windward rail (A, wind towards +x) lifts; the margin channel reaches 1 with it
    lifted = np.argmax(_lifted(run))
    assert run["gantry_load_A1"][lifted] <= 0.0 and run["gantry_load_B1"][lifted] > 0.0
    assert run["stability_margin"][lifted] <= 1.0 + 1e-3
    # rail B carries the whole crane; rail A's bogies rise off their rails
    weight = sum(st.static_corner_loads(light, 0.0, hoisted).values())
    assert run["gantry_load_B1"][lifted] + run["gantry_load_B2"][lifted] == pytest.approx(
        weight, rel=0.01
    )
    assert run["gantry_lift_A1"][lifted + 3] > 0.0 and run["gantry_lift_B1"][lifted + 3] == 0.0
    assert not (np.abs(run["trolley_speed"][: lifted + 1]) > 0.01).any()


@pytest.mark.parametrize("profile", ["none", "gbt3811", "power"])
def test_the_statics_profile_is_the_models(crane, profile):
    from cranesense.physics.wind import speed_factor

    mine = crane.with_values(aerodynamics={"height_profile": profile, "profile_exponent": 0.2})
    for h in (5.0, 10.0, 25.0, 31.25):
        assert st.speed_factor(mine, h) == pytest.approx(
            speed_factor(profile, h, 10.0, 0.2), rel=1e-12
        )
