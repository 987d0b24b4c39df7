"""The trolley on its four wheels against rigid-body statics and the closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.physics.simulation import payload_mass, simulate
from cranesense.physics.trolley import static_wheel_loads, wheel_offsets
from cranesense.spec import load_scenario
from tests.physics.helpers import still_scenario

G = 9.80665


def total_weight(crane, sc) -> float:
    return (crane.trolley.mass + payload_mass(crane, sc)) * G


def test_at_rest_loads_sum_to_weight_and_share_equally(crane):
    sc = still_scenario(duration=2.0)
    r = simulate(sc, crane)
    loads = r.wheel_loads()
    w = total_weight(crane, sc)
    assert np.allclose(loads.sum(axis=1), w, rtol=1e-3)
    assert np.allclose(loads, w / 4, rtol=1e-3)
    assert r.nominal_wheel_load == pytest.approx(dict.fromkeys(("FL", "FR", "RL", "RR"), w / 4))


def test_offset_centre_of_mass_loads_follow_lever_rule(crane):
    off = crane.with_values(trolley={"cm_offset_x": 0.4})
    sc = still_scenario(duration=1.0, payload={"mass": 0.0})
    r = simulate(sc, off)
    a = off.trolley.wheelbase
    w_t = off.trolley.mass * G
    w_p = payload_mass(off, sc) * G  # the rope hangs at the centre
    front = w_t * (0.5 + 0.4 / a) + w_p / 2
    loads = r.wheel_loads()[-1]
    assert loads[0] + loads[1] == pytest.approx(front, rel=1e-3)
    assert loads.sum() == pytest.approx(w_t + w_p, rel=1e-3)


def steady_wind(direction: float, speed: float = 30.0):
    return {"mean_speed": speed, "direction": direction, "turbulence": "none"}


def test_steady_lateral_wind_load_transfer_matches_statics(crane):
    sc = still_scenario(wind=steady_wind(np.pi / 2), duration=8.0)
    r = simulate(sc, crane)
    tr, ae = crane.trolley, crane.aerodynamics
    f_trolley = ae.drag_coefficient_trolley * 0.5 * ae.air_density * 30.0**2 * tr.windward_area_y
    rope_y = r["rope_tension"] * np.sin(r["phi"])
    expected = (f_trolley * tr.cp_height + rope_y * tr.sheave_height) / (tr.rail_gauge / 2)
    loads = r.wheel_loads()
    measured = loads[:, 0] + loads[:, 2] - loads[:, 1] - loads[:, 3]
    settled = r.time > 1.0
    assert np.max(np.abs(measured - expected)[settled]) < 0.02 * np.max(expected)
    assert np.all(measured[settled] > 0)  # the leeward (left, +y) rail carries more


def test_steady_longitudinal_wind_load_transfer_matches_statics(crane):
    # 30 m/s blows the preset's trolley off its brakes (test_carriage.py): hold it harder
    crane = crane.with_values(trolley={"adhesion": 10.0, "sliding_friction": 10.0})
    sc = still_scenario(wind=steady_wind(0.0), duration=8.0)
    r = simulate(sc, crane)
    tr, ae = crane.trolley, crane.aerodynamics
    f_trolley = ae.drag_coefficient_trolley * 0.5 * ae.air_density * 30.0**2 * tr.windward_area_x
    rope_x = r["rope_tension"] * np.sin(r["theta"]) * np.cos(r["phi"])
    expected = (f_trolley * tr.cp_height + rope_x * tr.sheave_height) / (tr.wheelbase / 2)
    loads = r.wheel_loads()
    measured = loads[:, 0] + loads[:, 1] - loads[:, 2] - loads[:, 3]
    settled = r.time > 1.0
    assert np.max(np.abs(measured - expected)[settled]) < 0.02 * np.max(expected)


def test_settlement_changes_loads_by_k_delta_over_four(crane):
    delta = 0.005
    sc = still_scenario(track={"settlement": {"FL": delta}}, duration=2.0)
    r = simulate(sc, crane)
    change = crane.wheels.stiffness * delta / 4
    nominal = total_weight(crane, sc) / 4
    assert change < nominal  # the closed form applies: no wheel lifts
    expected = nominal + change * np.array([-1.0, 1.0, 1.0, -1.0])
    assert np.allclose(r.wheel_loads(), expected, rtol=5e-3)


def test_large_settlement_lifts_the_settled_diagonal(crane):
    delta = 0.010
    sc = still_scenario(track={"settlement": {"FL": delta}}, duration=2.0)
    assert crane.wheels.stiffness * delta / 4 > total_weight(crane, sc) / 4
    r = simulate(sc, crane)
    loads = r.wheel_loads()
    w = total_weight(crane, sc)
    # the settled wheel hangs free; rocking on the diagonal is neutral, so it may just touch
    assert np.all(loads[:, 0] < 1e-9 * w)
    assert np.all(loads[:, 3] < 1e-3 * w)  # its diagonal carries (almost) nothing
    assert np.allclose(loads[:, 1], w / 2, rtol=1e-2)  # rocking on the FR-RL diagonal
    assert np.allclose(loads[:, 2], w / 2, rtol=1e-2)
    # the free diagonal hangs above its rails: rigid body, FR and RL compressed by W/2k each
    gaps = r["rail_gap_FL"] + r["rail_gap_RR"]
    compression = w / 2 / crane.wheels.stiffness
    assert np.allclose(gaps, delta - 2 * compression, rtol=1e-2)


def test_static_solver_three_legged_stance():
    x, y = wheel_offsets(3.0, 2.0, 0.0, 0.0)
    # a load far towards the front-left corner lifts the rear-right wheel
    loads, _ = static_wheel_loads(1e8, x, y, 1e5, pitch_moment=-1e5 * 0.9, roll_moment=-1e5 * 0.6)
    assert loads[3] == 0.0
    assert loads.sum() == pytest.approx(1e5, rel=1e-9)
    assert np.all(loads[:3] > 0)


def test_lateral_force_beyond_friction_slides_to_the_flange(crane):
    slippery = crane.with_values(trolley={"lateral_friction": 0.002})
    sc = still_scenario(wind=steady_wind(np.pi / 2, 35.0), duration=6.0)
    r = simulate(sc, slippery)
    clearance = slippery.wheels.flange_clearance
    offset = r["lateral_offset"]
    assert offset.max() > clearance  # it reached the flange
    # and the flange holds it within a millimetre of the free play
    assert offset.max() < clearance + 1e-3
    assert np.all(np.isfinite(offset))


def test_storm_gust_lifts_the_windward_wheel():
    sc = load_scenario("storm-gust")
    r = simulate(sc)
    assert r.time[-1] == pytest.approx(sc.duration)
    loads = r.wheel_loads()
    assert np.all(np.isfinite(loads))
    lifted = loads[:, 3] == 0.0  # RR: rear (windward for a wind towards +x), right
    assert lifted.any()
    # off its rail; a wheel pulling away faster than the contact damper relaxes also reads
    # zero for an instant while still touching
    assert np.mean(r["rail_gap_RR"][lifted] > 0) > 0.95
    assert r["vertical_lift"][lifted].max() > 0
    assert np.all(loads >= 0)
    # at the start, before the storm, every wheel still touched its rail
    assert np.all(loads[0] > 0)
