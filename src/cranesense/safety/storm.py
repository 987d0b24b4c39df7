"""Storm statics: wind along the rails, what holds each carriage, and the in-service wind limit.

Closed forms from the crane spec alone, shared by the offline assessment, the service and the
tests that hold the simulations to them. The wind speed is the speed at the crane (an
anemometer on the girder, or a scenario's speed with the preset's ``height_profile = "none"``).

* Wind along a carriage's rails: ``F = 0.5 rho v^2 sum(C A)`` times ``cos(dir) |cos(dir)|``
  (trolley, along ``x``: trolley, lifting beam and gate) or ``sin(dir) |sin(dir)|`` (gantry,
  along ``y``: structure, trolley, beam and gate).
* Holding force: a braked trolley ``adhesion * sum(N of braked wheels)``; a driven one what its
  drive can brake, ``adhesion * sum(N of driven wheels)``; the gantry ``adhesion * share * W``
  with its braked (or driven) share of the wheels, plus rail clamps and storm pin where engaged;
  the wheel coefficients times the rail's adhesion factor (REFERENCE.md, storm stability).
* Brake margin: holding force over the wind force along the rails; unbounded without wind.
* Sliding wind speed: ``v = sqrt(2 F_hold / (rho sum(C A)))``.
* In-service wind limit: the advisory thresholds times the load-dependent factor
  ``sqrt(a_ref m_H / A_W)`` (at most 1).

SI units: m/s, rad, kg, N, m^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from cranesense.spec import WHEELS, CraneSpec

CARRIAGES: tuple[str, ...] = ("trolley", "gantry")


def load_dependent_factor(
    hoisted_mass: float, wind_area: float, reference_area_per_mass: float
) -> float:
    """``sqrt(a_ref * m_H / A_W)``, at most 1: a load with more wind area lowers the limits.

    Parameters
    ----------
    hoisted_mass
        Everything on the rope, gate and lifting beam [kg].
    wind_area
        The load's wind area, drag coefficient times projected area [m^2].
    reference_area_per_mass
        Wind area per mass the crane's wind table assumes [m^2/kg] (1.2 m^2/t).
    """
    if wind_area <= 0.0:
        return 1.0
    return min(1.0, math.sqrt(reference_area_per_mass * max(hoisted_mass, 0.0) / wind_area))


def gate_hoisted(crane: CraneSpec, hoisted_mass: float) -> bool:
    """A gate hangs on the beam: more than 5% of the rated gate above the beam's mass."""
    return hoisted_mass - crane.hoist.lifting_beam_mass > 0.05 * crane.gate.rated_mass


def load_wind_area(crane: CraneSpec, hoisted_mass: float, area_ratio: float = 1.0) -> float:
    """Drag coefficient times the larger projected area of beam and gate [m^2]."""
    area = max(crane.hoist.lifting_beam_area_x, crane.hoist.lifting_beam_area_y)
    if gate_hoisted(crane, hoisted_mass):
        area += area_ratio * max(crane.gate.area_x, crane.gate.area_y)
    return crane.aerodynamics.drag_coefficient_gate * area


def wind_limits(crane: CraneSpec, hoisted_mass: float) -> tuple[float, float]:
    """In-service pre-alarm and alarm gust speeds for this hoisted mass [m/s]."""
    adv = crane.advisory
    factor = load_dependent_factor(
        hoisted_mass, load_wind_area(crane, hoisted_mass), adv.reference_area_per_mass
    )
    return adv.pre_alarm_wind * factor, adv.alarm_wind * factor


def drag_area(
    crane: CraneSpec,
    carriage: str,
    hoisted_mass: float,
    gate_area: tuple[float, float] | None = None,
) -> float:
    """``sum(C A)`` of what the wind pushes along the carriage's rails [m^2].

    ``gate_area`` (along x, along y) replaces the crane's gate where another gate hangs.
    """
    ae, tr, ho, ga = crane.aerodynamics, crane.trolley, crane.hoist, crane.gantry
    gx, gy = (crane.gate.area_x, crane.gate.area_y) if gate_area is None else gate_area
    if not gate_hoisted(crane, hoisted_mass) and gate_area is None:
        gx = gy = 0.0
    if carriage == "trolley":
        return ae.drag_coefficient_trolley * tr.windward_area_x + ae.drag_coefficient_gate * (
            ho.lifting_beam_area_x + gx
        )
    if carriage == "gantry":
        return (
            ae.drag_coefficient_gantry * ga.windward_area_y
            + ae.drag_coefficient_trolley * tr.windward_area_y
            + ae.drag_coefficient_gate * (ho.lifting_beam_area_y + gy)
        )
    raise ValueError(f"carriage must be one of {CARRIAGES}, got {carriage!r}")


def wind_force_along(
    crane: CraneSpec,
    carriage: str,
    wind_speed: float,
    direction: float,
    hoisted_mass: float,
    gate_area: tuple[float, float] | None = None,
) -> float:
    """Wind force along the carriage's rails, signed (+x or +y) [N]."""
    c = math.cos(direction) if carriage == "trolley" else math.sin(direction)
    q = 0.5 * crane.aerodynamics.air_density * wind_speed * abs(wind_speed)
    return q * c * abs(c) * drag_area(crane, carriage, hoisted_mass, gate_area)


def trolley_hold(
    crane: CraneSpec,
    wheel_loads: Sequence[float],
    braked: bool,
    adhesion_factor: float = 1.0,
) -> float:
    """What holds the trolley on its girder [N]: braked wheels, or what its drive can brake.

    ``wheel_loads`` in ``WHEELS`` order [N].
    """
    tr = crane.trolley
    wheels = tr.brakes if braked else tr.driven_wheels
    total = sum(max(float(wheel_loads[WHEELS.index(w)]), 0.0) for w in wheels)
    return tr.adhesion * adhesion_factor * total


def gantry_weight(crane: CraneSpec, hoisted_mass: float) -> float:
    """The crane's weight on its ground rails [N]."""
    mass = crane.gantry.mass + crane.trolley.mass + max(hoisted_mass, 0.0)
    return mass * crane.environment.gravity


def gantry_hold(
    crane: CraneSpec,
    hoisted_mass: float,
    braked: bool,
    clamps: bool = False,
    storm_pin: bool = False,
    adhesion_factor: float = 1.0,
) -> float:
    """What holds the gantry on its rails [N]: braked (or driven) wheels, clamps and pin."""
    ga = crane.gantry
    share = ga.brakes if braked else ga.driven_fraction
    hold = ga.adhesion * adhesion_factor * share * gantry_weight(crane, hoisted_mass)
    if clamps:
        hold += ga.clamp_count * ga.clamp_force
    if storm_pin:
        hold += ga.storm_pin_force
    return hold


def brake_margin(hold: float, wind_force: float) -> float:
    """Holding force over the wind force along the rails; ``inf`` without wind."""
    f = abs(wind_force)
    return math.inf if f <= 0.0 else hold / f


def sliding_wind_speed(crane: CraneSpec, hold: float, area: float) -> float:
    """Wind speed along the rails at which ``hold`` is overcome [m/s] (``inf`` without area)."""
    if area <= 0.0:
        return math.inf
    return math.sqrt(2.0 * hold / (crane.aerodynamics.air_density * area))
