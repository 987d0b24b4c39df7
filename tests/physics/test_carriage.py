"""Brakes that slip, rail clamps, the storm pin and end buffers against their closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.physics.simulation import nominal_wheel_loads_for, payload_mass, simulate
from cranesense.safety import storm
from cranesense.safety.storm_criteria import impacts
from cranesense.scenario import storm_ramp
from cranesense.spec import WHEELS, SpecError
from tests.physics.helpers import still_scenario


def _ramp(carriage: str, top: float, duration: float = 200.0, **sections):
    return storm_ramp(carriage, top, duration, **sections)


def _onset(run, carriage: str) -> float:
    """Wind speed when the carriage first moves faster than 10 mm/s."""
    v = np.abs(run[f"{carriage}_speed"])
    assert v.max() > 0.01, f"the {carriage} never slid"
    return float(run["wind_speed"][np.argmax(v > 0.01)])


def test_braked_trolley_slides_at_the_closed_form_wind(crane):
    sc = _ramp("trolley", 30.0)
    hoisted = payload_mass(crane, sc)
    loads = nominal_wheel_loads_for(crane, hoisted)
    hold = storm.trolley_hold(crane, [loads[w] for w in WHEELS], braked=True)
    expected = storm.sliding_wind_speed(crane, hold, storm.drag_area(crane, "trolley", hoisted))
    assert 20.0 < expected < 25.0  # the preset: two braked wheels of about 80 kN
    assert _onset(simulate(sc, crane), "trolley") == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize(("clamps", "top"), [(False, 60.0), (True, 120.0)])
def test_braked_gantry_slides_at_the_closed_form_wind_on_wet_rail(crane, clamps, top):
    sc = _ramp("gantry", top, gantry={"rail_clamps": clamps}, track={"adhesion_factor": 0.55})
    hoisted = payload_mass(crane, sc)
    hold = storm.gantry_hold(crane, hoisted, braked=True, clamps=clamps, adhesion_factor=0.55)
    expected = storm.sliding_wind_speed(crane, hold, storm.drag_area(crane, "gantry", hoisted))
    r = simulate(sc, crane)
    assert _onset(r, "gantry") == pytest.approx(expected, rel=0.05)
    # before the onset the brakes stand still exactly, as an ideal hold would
    calm = r["wind_speed"] < 0.9 * expected
    assert np.max(np.abs(r["gantry_y"][calm])) < 1e-9


def test_storm_pin_holds_to_its_design_force_then_shears(crane):
    sc = _ramp("gantry", 120.0, gantry={"storm_pin": True}, track={"adhesion_factor": 0.55})
    hoisted = payload_mass(crane, sc)
    area = storm.drag_area(crane, "gantry", hoisted)
    hold = storm.gantry_hold(crane, hoisted, braked=True, storm_pin=True, adhesion_factor=0.55)
    r = simulate(sc, crane)
    pin = r["storm_pin"]
    assert pin[0] == 1.0 and pin[-1] == 0.0
    sheared = float(r["wind_speed"][np.argmax(pin < 0.5)])
    assert sheared == pytest.approx(storm.sliding_wind_speed(crane, hold, area), rel=0.05)
    # the brakes alone cannot hold that wind: once the pin is gone, the crane slides
    assert _onset(r, "gantry") == pytest.approx(sheared, rel=0.02)


def test_a_slide_falls_to_the_kinetic_friction(crane):
    sc = _ramp("gantry", 60.0, track={"adhesion_factor": 0.55})
    r = simulate(sc, crane)
    sliding = np.abs(r["gantry_speed"]) > 0.1
    hoisted = payload_mass(crane, sc)
    g = crane.gantry
    weight = storm.gantry_weight(crane, hoisted)
    kinetic = g.kinetic_friction * 0.55 * g.brakes * weight
    np.testing.assert_allclose(
        np.abs(r["brake_force_gantry"][sliding]), kinetic, rtol=0, atol=0.01 * kinetic
    )


def _into_the_buffer(crane, carriage: str, speed: float):
    """A carriage coasting at ``speed`` into its +end buffer, nothing on the rope, no wind."""
    crane = crane.with_values(hoist={"lifting_beam_mass": 0.0})
    end = (crane.trolley if carriage == "trolley" else crane.gantry).travel_range[1]
    sections = {
        "payload": {"mass": 0.0},
        "trolley": {"brake": carriage != "trolley", "position0": 0.0},
        "gantry": {"brake": carriage != "gantry", "position0": 0.0},
        carriage: {"brake": False, "position0": end - 0.2, "speed0": speed},
    }
    return simulate(still_scenario(duration=2.0, output_rate=1000.0, **sections), crane), crane


@pytest.mark.parametrize("carriage", ["trolley", "gantry"])
def test_linear_buffer_peak_force_and_stroke(crane, carriage):
    spec = crane.trolley if carriage == "trolley" else crane.gantry
    buffer = spec.buffer.model_copy(update={"damping": 0.0})
    crane = crane.with_values(**{carriage: {"buffer": buffer.model_dump()}})
    r, crane = _into_the_buffer(crane, carriage, 0.5)
    # the speed it meets the buffer with (rolling resistance slowed it on the way)
    (_, speed, _, _), *_ = impacts(r.time, r[f"{carriage}_speed"], r[f"buffer_stroke_{carriage}"])
    mass = crane.trolley.mass + (crane.gantry.mass if carriage == "gantry" else 0.0)
    k = buffer.stiffness
    stroke = float(r[f"buffer_stroke_{carriage}"].max())
    assert stroke == pytest.approx(speed * math.sqrt(mass / k), rel=0.05)
    assert stroke < buffer.stroke  # the closed form holds: the buffer never went solid
    force = float(r[f"buffer_force_{carriage}"].max())
    assert force == pytest.approx(speed * math.sqrt(k * mass), rel=0.05)
    # it pushes back: the carriage leaves the buffer moving the other way
    assert r[f"{carriage}_speed"][-1] < -0.5 * speed
    assert speed == pytest.approx(0.5, rel=0.1)


def test_exhausted_stroke_meets_the_end_stop(crane):
    r, crane = _into_the_buffer(crane, "trolley", 3.0)
    buffer = crane.trolley.buffer
    assert r["buffer_stroke_trolley"].max() > buffer.stroke
    assert r["buffer_force_trolley"].max() > 3 * buffer.stiffness * buffer.stroke


def test_trolley_buffer_pitches_the_trolley(crane):
    # the buffer acts below the centre of mass: hitting the front end unloads the rear wheels
    r, _ = _into_the_buffer(crane, "trolley", 0.5)
    loads = r.wheel_loads()
    touching = r["buffer_force_trolley"] > 0.5 * r["buffer_force_trolley"].max()
    front = loads[touching][:, :2].sum(axis=1)
    rear = loads[touching][:, 2:].sum(axis=1)
    assert np.all(front > rear)


def test_bad_travel_and_rail_input_is_one_clear_line(crane):
    with pytest.raises(SpecError, match=r"trolley.position0 = 7 m is outside"):
        simulate(still_scenario(trolley={"position0": 7.0}), crane)
    bare = crane.with_values(gantry={"clamp_count": 0})
    with pytest.raises(SpecError, match="rail_clamps = true, but crane"):
        simulate(still_scenario(gantry={"rail_clamps": True}), bare)
    for factor in (0.0, 1.5):
        with pytest.raises(SpecError, match=r"track\.adhesion_factor"):
            still_scenario(track={"adhesion_factor": factor})
