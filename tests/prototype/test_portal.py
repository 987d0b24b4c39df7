"""The portal on MuJoCo: members, corner contacts, statics and sway against closed forms."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from cranesense.physics.simulation import nominal_wheel_loads, payload_mass
from cranesense.prototype.model import PrototypeModel
from cranesense.prototype.portal import MARGIN_CAP, sway_hinges
from cranesense.prototype.simulation import run_models, simulate
from cranesense.safety.stability import critical_winds
from cranesense.spec import load_crane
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


@pytest.fixture(scope="module")
def bare(crane):
    """No wind area on the hoist: the wind loads the structure and the trolley only."""
    return crane.with_values(hoist={"lifting_beam_area_x": 0.0, "lifting_beam_area_y": 0.0})


def overturning_per_pressure(crane, axis: str) -> float:
    """Wind moment about the ground rails over the dynamic pressure ``q`` [N*m / Pa]."""
    ga, tr, ae = crane.gantry, crane.trolley, crane.aerodynamics
    area, cp = (
        (ga.windward_area_x, ga.cp_height_x)
        if axis == "x"
        else (
            ga.windward_area_y,
            ga.cp_height_y,
        )
    )
    trolley = tr.windward_area_x if axis == "x" else tr.windward_area_y
    return ae.drag_coefficient_gantry * area * cp + ae.drag_coefficient_trolley * trolley * (
        ga.rail_height + tr.cp_height
    )


@pytest.mark.parametrize("axis", ["x", "y"])
def test_stability_margin_is_stabilising_over_overturning(bare, axis):
    """Steady 30 m/s across (x) or along (y) the rails, the trolley braked at mid-span:
    ``W lever / sum(F h)`` about the leeward rail (x) or the leeward end (y)."""
    v = 30.0
    sc = still(
        duration=1.0,
        payload={"mass": 0.0},
        wind={"mean_speed": v, "direction": 0.0 if axis == "x" else math.pi / 2},
    )
    r = simulate(sc, bare)
    ga = bare.gantry
    weight = (ga.mass + bare.trolley.mass + bare.hoist.lifting_beam_mass) * G
    lever = (ga.span if axis == "x" else ga.base) / 2
    q = 0.5 * bare.aerodynamics.air_density * v * v
    expected = weight * lever / (q * overturning_per_pressure(bare, axis))
    np.testing.assert_allclose(r["stability_margin"], expected, rtol=0.01)
    # the windward side unloads by the moment over the lever arm
    loads = corner_loads(r)[-1]
    windward = loads[0] + loads[1] if axis == "x" else loads[0] + loads[2]
    assert windward == pytest.approx(
        weight / 2 - q * overturning_per_pressure(bare, axis) / (2 * lever), rel=0.01
    )


def test_light_portal_lifts_its_windward_corners_at_the_statics_wind(bare):
    """A 20 t structure in a wind across the rails ramped 30 -> 50 m/s: rail A's corners
    unload to nothing, and lift, as the wind passes ``sqrt(W span/2 / (sum(C A h) rho/2))``,
    with the margin down to 1 (quasi-statically: the sway damped)."""
    # the light frame sways 0.13 m in this wind: damped hard, the ramp does not ring it
    light = bare.with_values(gantry={"mass": 20000.0, "sway_damping_x": 0.5, "sway_damping_y": 0.5})
    sc = still(
        duration=7.0,
        payload={"mass": 0.0},
        wind={"mean_speed": [[0.0, 30.0], [8.0, 50.0]], "direction": 0.0},
    )
    r = simulate(sc, light)
    ga = light.gantry
    weight = (ga.mass + light.trolley.mass + light.hoist.lifting_beam_mass) * G
    per_q = overturning_per_pressure(light, "x")
    tipping = math.sqrt(weight * ga.span / 2 / (0.5 * light.aerodynamics.air_density * per_q))
    unloaded = np.flatnonzero(r["gantry_load_A1"] + r["gantry_load_A2"] <= 0.0)
    assert unloaded.size, "rail A's corners never unloaded"
    k = int(unloaded[0])
    # 41.4 m/s; the hard-damped sway lags the 2.5 m/s-per-second ramp by about 2 zeta / omega
    # (0.2 s): 42.2 m/s measured
    assert r["wind_speed"][k] == pytest.approx(tipping, rel=0.03)
    assert r["stability_margin"][k] == pytest.approx(1.0, abs=1e-6)
    assert r["stability_margin"][k - 50] > 1.0
    for c in ("A1", "A2"):
        assert r[f"gantry_lift_{c}"][k - 10] == 0.0 and r[f"gantry_lift_{c}"][-1] > 1e-3
    for c in ("B1", "B2"):  # the leeward rail carries it all
        assert r[f"gantry_lift_{c}"][-1] == 0.0


def test_gantry_buffer_impact_on_the_portal(crane, rigid_gantry):
    """The gantry at 0.5 m/s into its +60 m end buffer: the peak force and stroke of the rigid
    gantry (the frame sways on, the base stops), and the frame's inertia moves load from the
    far end to the buffer's end, far more than the buffer's own moment."""
    from cranesense.prototype.crosscheck import impact

    sc = still(
        duration=2.0,
        payload={"mass": 0.0},
        gantry={"brake": False, "position0": 59.7, "speed0": 0.5},
    )
    portal, rigid = simulate(sc, crane), simulate(sc, rigid_gantry)
    a, b = impact(portal, "gantry"), impact(rigid, "gantry")
    assert a is not None and b is not None
    assert a.force == pytest.approx(b.force, rel=0.05)
    assert a.stroke == pytest.approx(b.stroke, rel=0.05)
    k = int(np.argmax(portal["buffer_force_gantry"]))
    loads = corner_loads(portal)[k]
    end_2, end_1 = loads[1] + loads[3], loads[0] + loads[2]
    buffer_only = portal["buffer_force_gantry"][k] * crane.gantry.buffer.height / crane.gantry.base
    assert end_2 - end_1 > 5 * buffer_only


LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"


@pytest.mark.parametrize(
    ("axis", "windward"), [("x", ("A1", "A2")), ("y", ("A1", "B1"))], ids=["across", "along"]
)
def test_light_portal_tips_at_the_critical_wind_of_cranesense_stability(axis, windward):
    """The light crane file of ``cranesense stability``, empty beam, trolley braked at
    mid-span, rail clamps set, wind ramped from 85% to 115% of its critical overturning speed:
    the windward
    corners unload as the wind passes it (2% early across the rails, measured: the light
    frame's sway moves its weight leeward)."""
    crane = load_crane(LIGHT)
    sc = still(duration=10.0, payload={"mass": 0.0})
    critical = critical_winds(crane, payload_mass(crane, sc), 0.0, nominal_wheel_loads(crane, sc))
    v = critical["overturn_across_rails" if axis == "x" else "overturn_along_rails"]
    sc = sc.replace(
        # on its brakes alone the crane would slide along the rails first (at 22 m/s)
        gantry={"rail_clamps": True},
        wind={
            "mean_speed": [[0.0, 0.85 * v], [10.0, 1.15 * v]],
            "direction": 0.0 if axis == "x" else math.pi / 2,
            "turbulence": "none",
        },
    )
    r = simulate(sc, crane)
    unloaded = np.flatnonzero(sum(r[f"gantry_load_{c}"] for c in windward) <= 0.0)
    assert unloaded.size, "the windward corners never unloaded"
    k = int(unloaded[0])
    assert r["wind_speed"][k] == pytest.approx(v, rel=0.05)
    assert r["stability_margin"][k] == pytest.approx(1.0, abs=1e-6)
    assert all(r[f"gantry_lift_{c}"][-1] > 0.0 for c in windward)
