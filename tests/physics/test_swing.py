"""Swing of the hoisted load against analytic pendulum results."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import ellipk

from cranesense.physics.simulation import payload_mass, simulate
from tests.physics.helpers import period, still_scenario

G = 9.80665
L = 12.0


def test_small_swing_period_braked(still_crane):
    sc = still_scenario(payload={"theta0": np.radians(1.0)}, duration=40.0)
    r = simulate(sc, still_crane)
    assert period(r.time, r["theta"]) == pytest.approx(2 * np.pi * np.sqrt(L / G), rel=0.005)


def test_large_swing_period_exact(still_crane):
    th0 = np.radians(60.0)
    sc = still_scenario(payload={"theta0": th0}, duration=40.0)
    r = simulate(sc, still_crane)
    expected = 4 * np.sqrt(L / G) * ellipk(np.sin(th0 / 2) ** 2)
    assert period(r.time, r["theta"]) == pytest.approx(expected, rel=0.005)


def test_linear_model_error_at_60_degrees(still_crane):
    """The linear model keeps the small-swing period: 7.3% short of the true one at 60 deg."""
    th0 = np.radians(60.0)
    sc = still_scenario(payload={"theta0": th0}, model={"swing": "linear"}, duration=40.0)
    r = simulate(sc, still_crane)
    t0 = 2 * np.pi * np.sqrt(L / G)
    true = 4 * np.sqrt(L / G) * ellipk(np.sin(th0 / 2) ** 2)
    measured = period(r.time, r["theta"])
    assert measured == pytest.approx(t0, rel=0.005)
    assert true / measured == pytest.approx(1.073182, rel=0.005)


def test_cubic_model_matches_its_own_duffing_period(still_crane):
    """Cubic variant, planar: th'' = -(g/l)(th - th^3/6), whose period is a quadrature."""
    th0 = np.radians(60.0)
    sc = still_scenario(payload={"theta0": th0}, model={"swing": "cubic"}, duration=40.0)
    r = simulate(sc, still_crane)
    w2 = G / L

    def potential(a: float) -> float:
        return w2 * (a**2 / 2 - a**4 / 24)

    quarter, _ = quad(lambda a: 1 / np.sqrt(2 * (potential(th0) - potential(a))), 0, th0)
    measured = period(r.time, r["theta"])
    assert measured == pytest.approx(4 * quarter, rel=0.005)
    # the truncated sine restores a little less than the true one: slightly too long, but
    # ten times nearer the exact period than the linear model
    exact = 4 * np.sqrt(L / G) * ellipk(np.sin(th0 / 2) ** 2)
    linear = 2 * np.pi * np.sqrt(L / G)
    assert measured > exact
    assert abs(measured - exact) < 0.1 * abs(exact - linear)


def test_free_trolley_period(still_crane):
    crane = still_crane.with_values(
        trolley={"rolling_resistance": 0.0, "windward_area_x": 0.0, "windward_area_y": 0.0}
    )
    sc = still_scenario(payload={"theta0": np.radians(1.0)}, trolley={"brake": False})
    r = simulate(sc, crane)
    big_m = crane.trolley.mass
    m = payload_mass(crane, sc)
    expected = 2 * np.pi * np.sqrt(L * big_m / (G * (big_m + m)))
    assert period(r.time, r["theta"]) == pytest.approx(expected, rel=0.01)
    # no external horizontal force: the centre of mass of trolley and load stays put
    load_x = r["trolley_x"] + r["rope_length"] * np.sin(r["theta"]) * np.cos(r["phi"])
    centre = (big_m * r["trolley_x"] + m * load_x) / (big_m + m)
    assert np.ptp(centre) < 1e-6


def swing_energy(r, m: float) -> np.ndarray:
    th, ph, l = r["theta"], r["phi"], r["rope_length"]
    kinetic = 0.5 * m * l**2 * (np.cos(ph) ** 2 * r["theta_rate"] ** 2 + r["phi_rate"] ** 2)
    return kinetic + m * G * l * (1 - np.cos(th) * np.cos(ph))


def test_undamped_swing_keeps_its_energy(still_crane):
    sc = still_scenario(payload={"theta0": 0.3, "phi0": 0.2, "phi_rate0": 0.1}, duration=60.0)
    r = simulate(sc, still_crane)
    e = swing_energy(r, payload_mass(still_crane, sc))
    assert np.max(np.abs(e / e[0] - 1)) < 1e-3


@pytest.mark.parametrize("variant", ["exact", "cubic", "linear"])
def test_variants_agree_for_tiny_swing(still_crane, variant):
    sc = still_scenario(payload={"theta0": 0.01, "phi0": -0.01}, duration=10.0)
    exact = simulate(sc, still_crane)
    other = simulate(sc.replace(model={"swing": variant}), still_crane)
    assert np.max(np.abs(other["theta"] - exact["theta"])) < 0.01 * 0.01


def test_rope_tension_of_hanging_load(still_crane):
    sc = still_scenario(duration=2.0)
    r = simulate(sc, still_crane)
    weight = payload_mass(still_crane, sc) * G
    assert r["rope_tension"] == pytest.approx(np.full_like(r.time, weight), rel=1e-9)


def test_hoisting_changes_rope_length_and_conserves_swing_sense(still_crane):
    sc = still_scenario(
        payload={"theta0": 0.05}, hoist={"speed": [[0.0, -0.1], [10.0, -0.1]]}, duration=10.0
    )
    r = simulate(sc, still_crane)
    assert r["rope_length"][-1] == pytest.approx(L - 1.0, abs=1e-6)
    # shortening the rope pumps the swing up (l^(3/2) theta_max is adiabatically invariant)
    first = np.abs(r["theta"][:400]).max()
    last = np.abs(r["theta"][-400:]).max()
    assert last > first
