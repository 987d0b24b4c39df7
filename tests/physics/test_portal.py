"""The portal: corner loads at rest, the trolley's load moving between the rails, the sway
modes, one-way coupling (the trolley's own results unchanged) and a crane without a portal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.physics.simulation import payload_mass, simulate, simulate_batch, sway_mass
from cranesense.safety.stability import static_corner_loads
from cranesense.spec import CORNERS
from cranesense.spec.crane import PORTAL_FIELDS
from tests.physics.helpers import period, still_scenario

PORTAL_CHANNELS = (
    *(f"gantry_load_{c}" for c in CORNERS),
    *(f"gantry_lift_{c}" for c in CORNERS),
    "gantry_tilt_x",
    "gantry_tilt_y",
    "gantry_sway_x",
    "gantry_sway_y",
    "stability_margin",
)


def corner_loads(run) -> np.ndarray:
    return np.column_stack([run[f"gantry_load_{c}"] for c in CORNERS])


POSITIONS = (-5.0, 0.0, 4.0)


@pytest.fixture(scope="module")
def at_rest(crane):
    scenarios = [
        still_scenario(
            duration=2.0, output_rate=20.0, trolley={"position0": x}, payload={"mass": m}
        )
        for x in POSITIONS
        for m in (20000.0, 0.0)
    ]
    return simulate_batch(scenarios, crane)


def test_corner_loads_at_rest_sum_to_the_weight(crane, at_rest):
    g = crane.environment.gravity
    for run in at_rest:
        weight = (crane.gantry.mass + crane.trolley.mass + payload_mass(crane, run.scenario)) * g
        total = corner_loads(run).sum(axis=1)
        # the contract asks 0.5%; a seated start on linear springs keeps it to rounding
        assert np.max(np.abs(total / weight - 1.0)) < 1e-6
        expected = static_corner_loads(
            crane, run.scenario.trolley.position0, payload_mass(crane, run.scenario)
        )
        np.testing.assert_allclose(corner_loads(run)[-1], list(expected.values()), rtol=1e-6)
        assert np.all(np.asarray([run[f"gantry_lift_{c}"] for c in CORNERS]) == 0.0)
        assert np.all(run["stability_margin"] == 100.0)  # nothing overturns it


def test_trolley_and_gate_moved_by_e_shift_p_e_over_span_between_the_rails(crane, at_rest):
    g, span = crane.environment.gravity, crane.gantry.span
    by_key = {(r.scenario.trolley.position0, r.scenario.payload.mass): r for r in at_rest}
    for mass in (20000.0, 0.0):
        centre = corner_loads(by_key[(0.0, mass)])[-1]
        for e in (-5.0, 4.0):
            loads = corner_loads(by_key[(e, mass)])[-1]
            p = (crane.trolley.mass + mass + crane.hoist.lifting_beam_mass) * g
            rail_b = loads[2] + loads[3] - centre[2] - centre[3]
            rail_a = loads[0] + loads[1] - centre[0] - centre[1]
            assert rail_b == pytest.approx(p * e / span, rel=0.05)
            assert rail_a == pytest.approx(-p * e / span, rel=0.05)


@pytest.fixture(scope="module")
def bare(crane):
    """Wind on the structure only: no trolley, beam or gate area, no gate."""
    return crane.with_values(
        trolley={"windward_area_x": 0.0, "windward_area_y": 0.0},
        hoist={"lifting_beam_area_x": 0.0, "lifting_beam_area_y": 0.0},
    )


@pytest.mark.parametrize("axis", ["x", "y"])
def test_sway_frequency_and_static_deflection_match_the_spec(bare, axis):
    ga = bare.gantry
    v = 20.0
    sc = still_scenario(
        duration=12.0,
        output_rate=200.0,
        payload={"mass": 0.0},
        wind={
            "mean_speed": [[0.0, 0.0], [0.02, v], [12.0, v]],
            "direction": 0.0 if axis == "x" else math.pi / 2,
        },
    )
    run = simulate(sc, bare)
    freq = getattr(ga, f"sway_frequency_{axis}")
    zeta = getattr(ga, f"sway_damping_{axis}")
    t, u = run.time, run[f"gantry_sway_{axis}"]
    late = t > 1.0
    measured = 1.0 / period(t[late], u[late])
    assert measured == pytest.approx(freq * math.sqrt(1.0 - zeta**2), rel=0.01)
    area = ga.windward_area_x if axis == "x" else ga.windward_area_y
    h_cp = ga.cp_height_x if axis == "x" else ga.cp_height_y
    force = (
        0.5
        * bare.aerodynamics.air_density
        * v**2
        * bare.aerodynamics.drag_coefficient_gantry
        * area
    )
    k = sway_mass(bare) * (2.0 * math.pi * freq) ** 2
    # u = u_s + exp(-s t) (A cos(w t) + B sin(w t)): least squares for u_s, A, B
    omega = 2.0 * math.pi * freq
    wd, decay = omega * math.sqrt(1.0 - zeta**2), zeta * omega
    env = np.exp(-decay * t[late])
    basis = np.column_stack(
        [np.ones(late.sum()), env * np.cos(wd * t[late]), env * np.sin(wd * t[late])]
    )
    static = np.linalg.lstsq(basis, u[late], rcond=None)[0][0]
    assert static == pytest.approx(force * h_cp / ga.rail_height / k, rel=0.01)


def test_the_trolley_runs_as_without_the_portal(crane):
    data = crane.values()
    for name in PORTAL_FIELDS:
        del data["gantry"][name]
    from cranesense.spec import parse_crane

    plain = parse_crane(data, source="no portal")
    sc = still_scenario(
        duration=4.0,
        output_rate=50.0,
        trolley={"brake": False, "torque": [[0.0, 0.0], [1.0, 12000.0], [4.0, 12000.0]]},
        wind={"mean_speed": [[0.0, 15.0], [4.0, 15.0]], "direction": 0.6},
    )
    with_portal, without = simulate_batch([sc], crane)[0], simulate_batch([sc], plain)[0]
    for name in with_portal.channels:
        if name in PORTAL_CHANNELS:
            assert np.all(np.isnan(without[name])), name
            assert np.all(np.isfinite(with_portal[name])), name
        else:
            np.testing.assert_array_equal(with_portal[name], without[name], err_msg=name)
