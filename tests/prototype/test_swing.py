"""Swing of the hoisted gate against pendulum oracles.

The prototype's gate is a rigid body of its real size: braked, it swings as a compound
pendulum, ``T = 4 sqrt(I_p / (m g d)) K(sin^2(a / 2))`` with ``I_p = I_cm + m d^2`` about the
drum and ``d`` the rope length to its centre of mass (``K`` the complete elliptic integral of
the first kind; ``2 pi sqrt(I_p / (m g d))`` for small swings).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ellipk

from cranesense.physics.simulation import payload_mass
from cranesense.prototype import PrototypeOptions, simulate
from cranesense.prototype.mjcf import payload_geometry, wheel_inertia

from .conftest import G, period, still

L = 12.0
STIFF_ROPE = PrototypeOptions(rope_rigidity=1e12)  # the oracles' rope does not stretch


def compound_period(inertia: float, mass: float, amplitude: float) -> float:
    pivot = inertia + mass * L**2
    return 4.0 * np.sqrt(pivot / (mass * G * L)) * ellipk(np.sin(amplitude / 2.0) ** 2)


@pytest.mark.parametrize(("angle", "degrees"), [("theta", 1.0), ("theta", 60.0), ("phi", 1.0)])
def test_braked_swing_is_the_compound_pendulums(still_air, angle, degrees):
    amplitude = np.radians(degrees)
    sc = still(duration=36.0, payload={f"{angle}0": amplitude})
    r = simulate(sc, still_air, options=STIFF_ROPE)
    geometry = payload_geometry(still_air, sc)
    axis = 1 if angle == "theta" else 0  # theta turns the gate about y, phi about x
    expected = compound_period(geometry.inertia[axis, axis], geometry.mass, amplitude)
    assert period(r.time, r[angle]) == pytest.approx(expected, rel=0.005)
    # the gate's own inertia makes it 1.6-2.7% slower than the reduced model's point mass
    point = compound_period(0.0, geometry.mass, amplitude)
    assert expected / point > 1.015


def test_point_payload_swings_as_a_simple_pendulum(still_air):
    sc = still(duration=36.0, payload={"theta0": np.radians(1.0)})
    options = PrototypeOptions(rope_rigidity=1e12, point_payload=True)
    r = simulate(sc, still_air, options=options)
    assert period(r.time, r["theta"]) == pytest.approx(2 * np.pi * np.sqrt(L / G), rel=0.005)


def test_free_trolley_coupled_period(point_crane):
    """Trolley free to roll: ``T = 2 pi sqrt(L M / (g (M + m)))``, the wheels' spin in ``M``."""
    sc = still(duration=20.0, payload={"theta0": np.radians(1.0)}, trolley={"brake": False})
    r = simulate(sc, point_crane, options=STIFF_ROPE)
    tr = point_crane.trolley
    spin = 4 * wheel_inertia(point_crane, STIFF_ROPE)[1] / tr.wheel_radius**2
    big_m = tr.mass + spin
    m = payload_mass(point_crane, sc)
    expected = 2 * np.pi * np.sqrt(L * big_m / (G * (big_m + m)))
    assert period(r.time, r["theta"]) == pytest.approx(expected, rel=0.01)
    # and the trolley swings against the load (it is not held)
    assert np.ptp(r["trolley_x"]) > 0.5 * m / (big_m + m) * L * np.radians(1.0)
