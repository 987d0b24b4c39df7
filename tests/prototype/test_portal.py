"""The portal on MuJoCo: members, corner contacts, statics and sway against closed forms."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cranesense.physics.simulation import payload_mass
from cranesense.prototype.model import PrototypeModel
from cranesense.prototype.portal import MARGIN_CAP, sway_hinges
from cranesense.prototype.simulation import run_models, simulate
from cranesense.spec.crane import CORNERS

from .conftest import G, period, still

MEMBERS = ("gantry", "sill_A", "sill_B", "leg_A", "leg_B", "girder")
SWAYING = (
    "leg_A",
    "leg_B",
    "girder",
    "trolley",
    "rope",
    *(f"wheel_{w}" for w in "FL FR RL RR".split()),
)
"""Bodies that turn rigidly on the sway hinges (the trolley braked on the girder)."""


def corner_loads(run) -> np.ndarray:
    return np.column_stack([run[f"gantry_load_{c}"] for c in CORNERS])


def test_members_keep_the_specs_structure(crane):
    pm = PrototypeModel(crane, still())
    m = pm.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # the model's reference pose: level, unswayed
    ids = [m.body(n).id for n in MEMBERS]
    mass = m.body_mass[ids].sum()
    assert mass == pytest.approx(crane.gantry.mass, rel=1e-12)
    com = (m.body_mass[ids, None] * d.xipos[ids]).sum(axis=0) / mass
    np.testing.assert_allclose(com, [0.0, 0.0, crane.gantry.cm_height], atol=1e-9)
    # the girder rails at the spec's height, the bogies on the ground rails at the corners
    assert d.body("girder").xpos[2] == pytest.approx(crane.gantry.rail_height, abs=1e-12)
    a, b = crane.gantry.span / 2, crane.gantry.base / 2
    for c in CORNERS:
        x, y = d.site(f"bogie_{c}").xpos[:2]
        assert (x, y) == pytest.approx((-a if c[0] == "A" else a, -b if c[1] == "1" else b))
    assert m.npair == 4 + 8 + 4
    assert not m.geom_contype.any() and not m.geom_conaffinity.any()
    np.testing.assert_allclose(
        pm.corner_static_stiffness(), crane.gantry.corner_stiffness, rtol=1e-9
    )


def test_corner_loads_at_rest_sum_to_the_cranes_weight(crane):
    sc = still(duration=1.0)
    r = simulate(sc, crane)
    weight = (crane.gantry.mass + crane.trolley.mass + payload_mass(crane, sc)) * G
    loads = corner_loads(r)
    np.testing.assert_allclose(loads.sum(axis=1), weight, rtol=0.005)
    # trolley at mid-span, symmetric crane: a quarter at each corner, nothing lifted
    np.testing.assert_allclose(loads, weight / 4.0, rtol=0.005)
    for c in CORNERS:
        assert np.all(r[f"gantry_lift_{c}"] == 0.0)
    assert np.all(r["stability_margin"] == MARGIN_CAP)  # nothing overturns it


def test_trolley_off_centre_shifts_p_e_over_span_between_rails(crane):
    e = 5.0
    sc = still(duration=1.0, trolley={"position0": e})
    r = simulate(sc, crane)
    load = (crane.trolley.mass + payload_mass(crane, sc)) * G
    loads = corner_loads(r)[-20:]
    weight = loads.sum(axis=1)
    rail_b = loads[:, 2] + loads[:, 3]
    shift = rail_b - weight / 2.0  # rail A loses what rail B gains
    np.testing.assert_allclose(shift, load * e / crane.gantry.span, rtol=0.05)
    # ends 1 and 2 alike: the trolley moves across the rails only
    np.testing.assert_allclose(loads[:, 0], loads[:, 1], rtol=1e-6)


@pytest.mark.parametrize("axis", ["x", "y"])
def test_hinge_stiffness_is_the_closed_form_of_the_models_inertia(crane, axis):
    """``k = (2 pi f)^2 I + g sum(m h)`` from MuJoCo's own bodies, in series with the base's
    rocking on its corners (``4 k_c lever^2``) under the hinge's moment and shear."""
    pm = PrototypeModel(crane, still())
    m = pm.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    joint = m.joint(f"gantry_sway_{axis}")
    hinge = d.xanchor[joint.id]
    axis_vec = d.xaxis[joint.id]
    inertia = moment = 0.0
    for name in SWAYING:
        b = m.body(name).id
        rot = d.ximat[b].reshape(3, 3)
        own = rot @ np.diag(m.body_inertia[b]) @ rot.T
        r = d.xipos[b] - hinge
        inertia += axis_vec @ own @ axis_vec + m.body_mass[b] * (r @ r - (r @ axis_vec) ** 2)
        moment += m.body_mass[b] * r[2]
    ga = crane.gantry
    freq = ga.sway_frequency_x if axis == "x" else ga.sway_frequency_y
    lever = (ga.span if axis == "x" else ga.base) / 2
    frame = (2 * math.pi * freq) ** 2 * inertia + G * moment
    rocking = 4 * ga.corner_stiffness * lever**2
    shear = 1 + hinge[2] * moment / inertia
    expected = frame / (1 - shear * frame / rocking)
    assert m.jnt_stiffness[joint.id] == pytest.approx(expected, rel=1e-9)
    assert sway_hinges(crane)[axis].inertia == pytest.approx(inertia, rel=1e-9)


@pytest.mark.parametrize("axis", ["x", "y"])
def test_free_sway_rings_at_the_specs_frequency(still_air, axis):
    """The frame let go from a small sway, trolley braked, an empty lifting beam on the rope."""
    sc = still(duration=3.0, output_rate=200.0, payload={"mass": 0.0})
    pm = PrototypeModel(still_air, sc)
    pm.state0[1 + pm.qadr[f"gantry_sway_{axis}"]] += 3e-4  # about 9 mm at the girder
    r = run_models([pm])[0]
    ga = still_air.gantry
    freq = ga.sway_frequency_x if axis == "x" else ga.sway_frequency_y
    sway = r[f"gantry_sway_{axis}"]
    assert 1.0 / period(r.time, sway) == pytest.approx(freq, rel=0.02)
    # and it dies out at about the spec's damping: logarithmic decrement over the peaks
    peaks = [i for i in range(1, sway.size - 1) if sway[i - 1] < sway[i] >= sway[i + 1]]
    cycles = len(peaks) - 1
    zeta = math.log(sway[peaks[0]] / sway[peaks[-1]]) / (2 * math.pi * cycles)
    damping = ga.sway_damping_x if axis == "x" else ga.sway_damping_y
    assert zeta == pytest.approx(damping, rel=0.5)
