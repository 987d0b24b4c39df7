"""Brakes that slip, the storm pin and the end buffers, against the reduced model and statics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.physics.simulation import simulate as simulate_reduced
from cranesense.prototype import simulate
from cranesense.prototype.crosscheck import carriage_scenarios, impact, slide_onset

from .conftest import G


@pytest.fixture(scope="module")
def scenarios():
    return {sc.name: sc for sc in carriage_scenarios()}


def test_buffer_impact_agrees_with_the_reduced_model(crane, scenarios):
    sc = scenarios["buffer-impact"].replace(duration=3.0)
    proto, reduced = impact(simulate(sc, crane)), impact(simulate_reduced(sc, crane))
    assert proto is not None and reduced is not None
    assert proto.speed == pytest.approx(reduced.speed, rel=0.02)
    assert proto.speed == pytest.approx(crane.trolley.max_speed, rel=0.03)
    # the prototype's wheels spin: 500 kg more in travel, a few % more force and stroke
    assert proto.force == pytest.approx(reduced.force, rel=0.08)
    assert proto.stroke == pytest.approx(reduced.stroke, rel=0.08)
    # a spring of the buffer's rate, hit by the trolley and its wheels
    buf = crane.trolley.buffer
    m = crane.trolley.mass
    assert proto.stroke == pytest.approx(proto.speed * math.sqrt(m / buf.stiffness), rel=0.15)


def test_storm_slide_onset_agrees_and_matches_the_statics(crane, scenarios):
    sc = scenarios["storm-slide"]
    proto, reduced = simulate(sc, crane), simulate_reduced(sc, crane)
    onset = slide_onset(proto)
    assert onset is not None and onset == pytest.approx(slide_onset(reduced), abs=0.1)
    # the brakes let go at their static hold, then slide at the kinetic friction
    ga, tr = crane.gantry, crane.trolley
    weight = (tr.mass + ga.mass + 20000.0 + crane.hoist.lifting_beam_mass) * G
    factor = sc.track.adhesion_factor
    hold = ga.adhesion * factor * ga.brakes * weight
    brake = proto["brake_force_gantry"]
    assert np.max(np.abs(brake)) == pytest.approx(hold, rel=1e-3)
    assert abs(brake[-1]) == pytest.approx(ga.kinetic_friction * factor * ga.brakes * weight, 0.02)
    assert np.ptp(proto["trolley_x"]) < 1e-4  # its wind is across the girder


def test_storm_pin_shears(crane, scenarios):
    sc = scenarios["storm-slide"].replace(
        duration=5.0,
        gantry={"storm_pin": True},
        wind={"mean_speed": [[0.0, 60.0], [5.0, 130.0]]},
    )
    proto, reduced = simulate(sc, crane), simulate_reduced(sc, crane)
    for run in (proto, reduced):
        pin = run["storm_pin"]
        assert pin[0] == 1.0 and pin[-1] == 0.0
    sheared = [run.time[np.argmax(run["storm_pin"] < 0.5)] for run in (proto, reduced)]
    assert sheared[0] == pytest.approx(sheared[1], abs=0.1)


def test_braked_trolley_slips_in_a_storm_along_the_girder(crane):
    """Wind along the girder beyond the braked wheels' friction: the trolley slides."""
    from .conftest import still

    sc = still(
        duration=3.0,
        wind={"mean_speed": [[0.0, 30.0], [3.0, 60.0]], "direction": 0.0},
    )
    proto, reduced = simulate(sc, crane), simulate_reduced(sc, crane)
    assert slide_onset(proto, "trolley") == pytest.approx(slide_onset(reduced, "trolley"), abs=0.1)
    braked = sum(proto[f"wheel_load_{w}"][0] for w in crane.trolley.brakes)
    hold = crane.trolley.adhesion * braked
    assert np.max(np.abs(proto["brake_force_trolley"])) == pytest.approx(hold, rel=0.05)
