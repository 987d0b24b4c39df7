"""The whole crane's wind envelope statics (safety/wind_envelope.py) against the closed forms of
safety/stability.py and safety/storm.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cranesense.physics.simulation import nominal_wheel_loads_for
from cranesense.safety import stability as st
from cranesense.safety import storm
from cranesense.safety import wind_envelope as we
from cranesense.spec import load_crane, parse_crane

LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"
ACROSS, ALONG = 0.0, math.pi / 2
REL = 1e-9  # the same closed forms, rounding only


def _onsets(crane, gate: float, directions, trolley_x: float = 0.0, clamps: bool = False):
    hoisted = gate + crane.hoist.lifting_beam_mass
    wheels = nominal_wheel_loads_for(crane, hoisted)
    return we.statics_onsets(crane, directions, hoisted, trolley_x, wheels, clamps), hoisted


def _with(crane, group: str, **values):
    data = crane.values()
    data[group].update(values)
    return parse_crane(data, source="variant.toml")


@pytest.mark.parametrize("clamps", [False, True])
def test_along_the_rails_the_boundary_is_the_gantry_sliding_speed(crane, clamps):
    # the corner-load alarm raised to lift-off, so that only the ultimate states remain
    loose = _with(crane, "safety", corner_load_alarm=1.0)
    on, hoisted = _onsets(loose, 20000.0, [ALONG, -ALONG], clamps=clamps)
    boundary, binds = we.binding(on)
    hold = storm.gantry_hold(loose, hoisted, True, clamps)
    slide = storm.sliding_wind_speed(loose, hold, st.sliding_drag_area(loose, "gantry", hoisted))
    if not clamps:
        assert binds == ["gantry_slide", "gantry_slide"]
        np.testing.assert_allclose(boundary, slide, rtol=REL)
    np.testing.assert_allclose(on["gantry_slide"], slide, rtol=REL)
    assert np.all(np.isinf(on["trolley_slide"]))  # no wind along the girder


def test_across_the_rails_the_lower_of_overturning_and_corner_load(crane):
    on, hoisted = _onsets(crane, 20000.0, [ACROSS, math.pi])
    tip = st.overturning_wind_speed(crane, "x", 0.0, hoisted)
    np.testing.assert_allclose(on["overturning"], tip, rtol=REL)
    # centred trolley, centred drum: the windward pair carries (W a - M_ov) / (2 a), so a
    # corner changes by the alarm at sqrt(alarm / margin_alarm) times the tipping speed
    lim = crane.safety
    ratio = math.sqrt(lim.corner_load_alarm * lim.stability_margin_alarm)
    np.testing.assert_allclose(on["gantry_corner"], ratio * tip, rtol=REL)
    statics = {k: v for k, v in on.items() if k != "trolley_slide"}
    boundary, binds = we.binding(statics)
    np.testing.assert_allclose(boundary, np.minimum(on["overturning"], on["gantry_corner"]))
    assert binds == ["gantry_corner", "gantry_corner"]


def test_the_corner_onset_is_where_a_corner_changes_by_the_alarm(crane):
    theta = np.radians([0.0, 30.0, 60.0, 90.0, 200.0])
    x = 4.0  # off-centre: the corners' static loads differ
    on, hoisted = _onsets(crane, 20000.0, theta, trolley_x=x)
    n0 = st.static_corner_loads(crane, x, hoisted)
    a, b = crane.gantry.span / 2, crane.gantry.base / 2
    kx = st.overturning_per_pressure(st.wind_parts(crane, "x", hoisted))
    ky = st.overturning_per_pressure(st.wind_parts(crane, "y", hoisted))
    rho = crane.aerodynamics.air_density
    for t, v in zip(theta, on["gantry_corner"], strict=True):
        q = 0.5 * rho * v * v
        mx, my = q * math.cos(t) * abs(math.cos(t)) * kx, q * math.sin(t) * abs(math.sin(t)) * ky
        signs = {"A1": (-1, -1), "A2": (-1, 1), "B1": (1, -1), "B2": (1, 1)}
        change = max(
            abs(mx * sx / (4 * a) + my * sy / (4 * b)) / n0[c] for c, (sx, sy) in signs.items()
        )
        assert change == pytest.approx(crane.safety.corner_load_alarm, rel=1e-9)


def test_oblique_wind_scales_each_axis_by_its_component(crane):
    theta = np.radians(np.arange(0.0, 360.0, 7.5))
    on, hoisted = _onsets(crane, 20000.0, theta)
    c, s = np.abs(np.cos(theta)), np.abs(np.sin(theta))
    x_axis = c > 1e-9
    y_axis = s > 1e-9
    slide_x = on["trolley_slide"][0]
    np.testing.assert_allclose(on["trolley_slide"][x_axis] * c[x_axis], slide_x, rtol=REL)
    slide_y = on["gantry_slide"][12]  # 90 deg
    np.testing.assert_allclose(on["gantry_slide"][y_axis] * s[y_axis], slide_y, rtol=REL)
    tip_x = st.overturning_wind_speed(crane, "x", 0.0, hoisted)
    tip_y = st.overturning_wind_speed(crane, "y", 0.0, hoisted)
    with np.errstate(divide="ignore"):
        expected = np.minimum(tip_x / c, tip_y / s)
    np.testing.assert_allclose(on["overturning"], expected, rtol=REL)
    # symmetric crane, centred trolley: the envelope has both mirror symmetries
    np.testing.assert_allclose(on["gantry_corner"], on["gantry_corner"][::-1][np.r_[-1, :47]])


def test_the_light_portal_tips_first_across_the_rails_the_preset_does_not(crane):
    light = load_crane(LIGHT)
    ultimate = ("trolley_slide", "gantry_slide", "overturning")
    out = {}
    for name, c in (("preset", crane), ("light", light)):
        on, hoisted = _onsets(c, 0.0, [ACROSS, ALONG])
        boundary, binds = we.binding({k: on[k] for k in ultimate})
        out[name] = boundary, binds, hoisted
    boundary, binds, hoisted = out["light"]
    assert binds[0] == "overturning"  # 24.7 m/s, before its trolley slides at 31.1 m/s
    assert boundary[0] == pytest.approx(st.overturning_wind_speed(light, "x", 0.0, hoisted))
    assert boundary[0] == pytest.approx(24.68, abs=0.01)  # docs/model.md
    assert binds[1] == "gantry_slide"  # 22.0 m/s along the rails, before it tips (27.6)
    boundary, binds, _ = out["preset"]
    assert binds == ["trolley_slide", "gantry_slide"]  # its portal needs 97 m/s to tip
    assert boundary[0] == pytest.approx(31.08, abs=0.01)


def test_binding_ties_none_and_bad_names():
    boundary, binds = we.binding(
        {"overturning": np.array([10.0, np.inf]), "gantry_corner": np.array([10.0, np.nan])}
    )
    assert binds == ["gantry_corner", None]  # a tie goes to the criterion listed first
    assert boundary[0] == 10.0 and math.isinf(boundary[1])
    with pytest.raises(ValueError, match="unknown criteria"):
        we.binding({"tipping": np.array([1.0])})
    with pytest.raises(ValueError, match="no criteria"):
        we.binding({})


def test_a_crane_without_a_portal_is_refused(crane):
    from cranesense.spec.crane import PORTAL_FIELDS

    data = crane.values()
    for name in PORTAL_FIELDS:
        del data["gantry"][name]
    plain = parse_crane(data, source="old.toml")
    with pytest.raises(ValueError, match="has no portal"):
        we.statics_onsets(plain, [0.0], 1500.0, 0.0, nominal_wheel_loads_for(plain, 1500.0))
    with pytest.raises(ValueError, match="finite"):
        we.statics_onsets(crane, [math.nan], 1500.0, 0.0, nominal_wheel_loads_for(crane, 1500.0))


@pytest.mark.parametrize(
    ("which", "carriage", "top", "gate", "degrees"),
    [("preset", "gantry", 50.0, 20000.0, 90.0), ("light", "trolley", 20.0, 0.0, 30.0)],
)
def test_the_corner_onset_is_the_simulated_one_on_a_slow_ramp(
    crane, which, carriage, top, gate, degrees
):
    from cranesense.physics.simulation import simulate_batch
    from cranesense.scenario import storm_ramp
    from cranesense.spec import CORNERS

    c = crane if which == "preset" else load_crane(LIGHT)
    # an alarm the ramp reaches before a carriage slides: the onset, not the limit, is tested
    c = c.with_values(safety={"corner_load_warning": 0.1, "corner_load_alarm": 0.2})
    theta = math.radians(degrees)
    ramp = storm_ramp(carriage, top, 200.0, payload_mass=gate, output_rate=10.0,
                      wind={"direction": theta})  # fmt: skip
    run = simulate_batch([ramp], c)[0]
    on, hoisted = _onsets(c, gate, [theta])
    loads = np.column_stack([run[f"gantry_load_{k}"] for k in CORNERS])
    nominal = st.static_corner_load_array(c, run["trolley_x"], hoisted)
    fired = np.max(np.abs(loads / nominal - 1.0), axis=1) >= c.safety.corner_load_alarm
    assert fired.any()
    simulated = float(run["wind_speed"][np.argmax(fired)])
    # the ramp is slow (0.25 m/s per s at most): the load hangs still, the portal sways little
    assert simulated == pytest.approx(on["gantry_corner"][0], rel=0.01)
