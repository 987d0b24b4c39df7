"""The generated model: built from the spec, calibrated, and its statics and contact dynamics."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cranesense.physics.simulation import payload_mass
from cranesense.physics.trolley import static_wheel_loads, wheel_offsets
from cranesense.prototype import PrototypeOptions
from cranesense.prototype.mjcf import generate_mjcf, payload_geometry
from cranesense.prototype.model import PrototypeModel
from cranesense.prototype.simulation import run_models, simulate
from cranesense.spec import WHEELS

from .conftest import G, still


def test_mjcf_follows_the_spec(crane):
    wide = crane.with_values(trolley={"rail_gauge": 3.4, "wheelbase": 2.8})
    m = mujoco.MjModel.from_xml_string(generate_mjcf(wide, still()))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    fl, rr = d.body("wheel_FL").xpos, d.body("wheel_RR").xpos
    np.testing.assert_allclose(fl - rr, [2.8, 3.4, 0.0], atol=1e-12)
    # every contact is an explicit pair: no geom collides on its own
    assert not m.geom_contype.any() and not m.geom_conaffinity.any()
    assert m.npair == 4 + 8 + 4  # wheels, flange guides, the portal's corners
    gate = payload_geometry(crane, still())
    assert gate.gate[1] * gate.gate[2] == pytest.approx(crane.gate.area_x)
    assert gate.gate[0] * gate.gate[2] == pytest.approx(crane.gate.area_y)


def test_models_of_any_scenarios_have_the_same_sizes(crane):
    a = PrototypeModel(crane, still())
    b = PrototypeModel(
        crane,
        still(payload={"mass": 0.0, "rope_length": 5.0}, track={"settlement": {"RL": 0.004}}),
    )
    for name in ("nq", "nv", "nu", "nbody", "nsensordata"):
        assert getattr(a.model, name) == getattr(b.model, name)
    assert a.nstate == b.nstate and a.ncontrol == b.ncontrol


def test_trolley_keeps_the_specs_mass_properties(crane):
    pm = PrototypeModel(crane, still())
    m, d = pm.model, mujoco.MjData(pm.model)
    mujoco.mj_forward(m, d)
    bodies = [m.body(n).id for n in ("trolley", "rope", *(f"wheel_{w}" for w in WHEELS))]
    mass = sum(m.body_mass[b] for b in bodies)
    com = sum(m.body_mass[b] * d.xipos[b] for b in bodies) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        r = d.xipos[b] - com
        rot = d.ximat[b].reshape(3, 3)
        own = rot @ np.diag(m.body_inertia[b]) @ rot.T
        inertia += own + m.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
    tr = crane.trolley
    assert mass == pytest.approx(tr.mass, rel=1e-12)
    base = d.body("trolley").xpos
    np.testing.assert_allclose(
        com - base, [tr.cm_offset_x, tr.cm_offset_y, tr.cm_height], atol=1e-9
    )
    assert inertia[0, 0] == pytest.approx(tr.inertia_roll, rel=1e-9)
    assert inertia[1, 1] == pytest.approx(tr.inertia_pitch, rel=1e-9)


def test_each_wheel_carries_a_quarter_of_the_weight(crane):
    sc = still(duration=1.0)
    r = simulate(sc, crane)
    quarter = (crane.trolley.mass + payload_mass(crane, sc)) * G / 4.0
    for w in WHEELS:
        assert r[f"wheel_load_{w}"] == pytest.approx(np.full(r.time.size, quarter), rel=0.005)
        assert r.nominal_wheel_load[w] == pytest.approx(quarter, rel=1e-9)


def test_static_stiffness_is_the_specs(crane):
    r = simulate(still(duration=1.0), crane)
    k = crane.wheels.stiffness
    for w in WHEELS:
        # measured: load over the wheel's compression into its rail
        measured = r[f"wheel_load_{w}"][-50:] / -r[f"rail_gap_{w}"][-50:]
        assert measured == pytest.approx(np.full(50, k), rel=0.02)
    model = PrototypeModel(crane, still())
    np.testing.assert_allclose(model.static_stiffness(), k, rtol=1e-9)


def test_settled_rail_shares_the_load_as_the_statics_say(crane):
    settle = {"RR": 0.005}
    sc = still(duration=1.0, track={"settlement": settle})
    r = simulate(sc, crane)
    tr = crane.trolley
    x, y = wheel_offsets(tr.wheelbase, tr.rail_gauge, tr.cm_offset_x, tr.cm_offset_y)
    expected, _ = static_wheel_loads(
        crane.wheels.stiffness,
        x,
        y,
        (tr.mass + payload_mass(crane, sc)) * G,
        settlement=np.array([settle.get(w, 0.0) for w in WHEELS]),
    )
    nominal = r.nominal_wheel_load["FL"]
    for i, w in enumerate(WHEELS):
        assert r[f"wheel_load_{w}"][-1] == pytest.approx(expected[i], abs=0.005 * nominal)


@pytest.mark.parametrize("impedance", [0.05, 0.9])
def test_heave_rings_at_the_spring_with_the_added_mass(rigid_gantry, impedance):
    """The contact's consequence: the heave frequency is the spring's with ``1 / R`` added
    (on a rigid gantry: the portal's own heave on its corners would couple in)."""
    crane = rigid_gantry
    sc = still(duration=0.5, output_rate=1000.0, payload={"mass": 0.0})
    # a soft rope: the hanging beam does not take part (as in the reduced model)
    pm = PrototypeModel(crane, sc, PrototypeOptions(impedance=impedance, rope_rigidity=1e5))
    pm.state0[1 + pm.qadr["trolley_z"]] -= 2e-4  # pressed 0.2 mm deeper, then let go
    r = run_models([pm])[0]
    gap = r["rail_gap_FL"] - r["rail_gap_FL"].mean()
    up = np.flatnonzero((gap[:-1] < 0) & (gap[1:] >= 0))
    crossing = r.time[up] - gap[up] * (r.time[up + 1] - r.time[up]) / (gap[up + 1] - gap[up])
    measured = 1.0 / np.mean(np.diff(crossing))
    k, m = 4 * crane.wheels.stiffness, crane.trolley.mass
    spring = np.sqrt(k / m) / (2 * np.pi)
    expected = np.sqrt(k / (m + pm.added_mass().sum())) / (2 * np.pi)
    assert measured == pytest.approx(expected, rel=0.01)
    if impedance == 0.05:  # the default: within 1% of the spring
        assert measured > 0.99 * spring
    else:
        assert measured < 0.7 * spring
