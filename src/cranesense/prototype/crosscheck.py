"""Cross-checking the reduced-order model against the prototype: scenarios and agreement.

The agreement of two runs of one scenario is measured per channel as a root-mean-square
difference over the common time grid: wheel loads relative to each wheel's nominal load, the
lateral offset in metres, the swing angles in radians. Impact transients (a wheel leaving or
meeting its rail in either run, and :data:`TRANSIENT_WINDOW` around it) are left out of the
wheel-load figure and reported apart. The carriage scenarios are measured by their events:
the end buffer's force peak, its stroke and the impact speed (:func:`impact`), and the time a
braked carriage starts to slide (:func:`slide_onset`). The whole-crane scenarios
(:func:`portal_scenarios`) are measured on the portal's corner loads, RMS relative to each
corner's nominal (static) load (:func:`portal_agreement`), against the other model or against
the closed-form statics of the run's own loads (:func:`corner_statics`). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cranesense.physics.simulation import RunResult, payload_mass
from cranesense.physics.wind import speed_factor
from cranesense.prototype.liftoff import LOAD_FLOOR
from cranesense.prototype.portal import (
    CORNER_SIGNS,
    portal_layout,
    static_corner_loads,
    sway_hinges,
)
from cranesense.spec import WHEELS, CraneSpec, Scenario, load_scenario
from cranesense.spec.crane import CORNERS

TRANSIENT_WINDOW = 0.1
"""Time [s] either side of a wheel's contact change left out as an impact transient."""


SLIDE_SPEED = 0.01
"""A braked carriage faster than this has started to slide [m/s]."""


def carriage_scenarios() -> list[Scenario]:
    """The end-buffer impact and the storm slide.

    ``buffer-impact``: the trolley from 5 m, driven at full torque to its rated speed into the
    +6 m end buffer, the 20 t gate hoisted, no wind. ``storm-slide``: both carriages braked on
    a wet rail (``adhesion_factor`` 0.55), no clamps or pin, the wind along the rails ramped
    from 0 to 50 m/s in 12 s, past the 39 m/s at which the gantry's brakes let go.
    """
    hazard = load_scenario("paper-hazard")
    return [
        hazard.replace(
            name="buffer-impact",
            description="trolley driven at rated speed into its +6 m end buffer, 20 t gate",
            duration=6.0,
            trolley={"position0": 5.0, "torque": [[0.0, 0.0], [0.5, 9000.0], [6.0, 9000.0]]},
            wind={"mean_speed": 0.0, "turbulence": "none"},
        ),
        hazard.replace(
            name="storm-slide",
            description="braked on a wet rail, wind along the rails ramped 0-50 m/s: it slides",
            duration=12.0,
            trolley={"brake": True, "torque": [[0.0, 0.0]]},
            gantry={"brake": True},
            track={"adhesion_factor": 0.55},
            wind={
                "mean_speed": [[0.0, 0.0], [12.0, 50.0]],
                "direction": math.pi / 2.0,
                "turbulence": "none",
            },
        ),
    ]


@dataclass(frozen=True)
class Impact:
    """A carriage's first impact on an end buffer: peak force [N], stroke [m], speed [m/s]
    just before contact and contact time [s]; ``None`` where it never touches."""

    force: float
    stroke: float
    speed: float
    time: float


def impact(run: RunResult, carriage: str = "trolley") -> Impact | None:
    """The first buffer impact of ``carriage`` (``trolley`` or ``gantry``) in a run."""
    force = run[f"buffer_force_{carriage}"]
    touching = np.flatnonzero(force > 0.0)
    if touching.size == 0:
        return None
    first = int(touching[0])
    # the impact ends when the buffer lets go again
    gaps = np.flatnonzero(force[first:] <= 0.0)
    last = first + int(gaps[0]) if gaps.size else force.size
    speed = run[f"{carriage}_speed"][max(first - 1, 0)]
    return Impact(
        force=float(force[first:last].max()),
        stroke=float(run[f"buffer_stroke_{carriage}"][first:last].max()),
        speed=float(abs(speed)),
        time=float(run.time[first]),
    )


def slide_onset(run: RunResult, carriage: str = "gantry") -> float | None:
    """Time [s] a braked carriage first passes :data:`SLIDE_SPEED`; ``None``: it holds."""
    moving = np.flatnonzero(np.abs(run[f"{carriage}_speed"]) > SLIDE_SPEED)
    return float(run.time[moving[0]]) if moving.size else None


def crosscheck_scenarios() -> list[Scenario]:
    """The cross-check's scenarios: the built-in ``calm``, ``paper-hazard`` and
    ``storm-gust`` and three more (the carriage scenarios are :func:`carriage_scenarios`).

    ``paper-hazard-settled``: the paper's case with the rear-right rail support 5 mm down
    (the paper's settlement). ``crosswind``: the trolley driven with the 20 t gate while the
    wind rises to 25 m/s across the rails (Kaimal gusts, 15%): lateral offset and ``phi``.
    ``hoist-swing``: the gate released swinging in both planes while it is hoisted 0.7 m and
    the trolley travels in a light quartering wind.
    """
    hazard = load_scenario("paper-hazard")
    return [
        load_scenario("calm"),
        hazard,
        load_scenario("storm-gust"),
        hazard.replace(
            name="paper-hazard-settled",
            description="paper-hazard with the rear-right rail support settled by 5 mm",
            track={"settlement": {"RR": 0.005}},
        ),
        hazard.replace(
            name="crosswind",
            description="trolley driven with the 20 t gate, wind rising to 25 m/s across the rails",
            seed=4,
            trolley={"torque": [[0.0, 0.0], [2.0, 7500.0], [10.0, 7500.0]]},
            wind={
                "mean_speed": [[0.0, 10.0], [3.0, 25.0], [10.0, 25.0]],
                "direction": math.pi / 2.0,
                "turbulence": "kaimal",
                "intensity": 0.15,
            },
        ),
        hazard.replace(
            name="hoist-swing",
            description="gate swinging in both planes, hoisted 0.7 m while the trolley travels",
            seed=5,
            payload={"theta0": 0.1, "phi0": 0.05},
            trolley={"torque": [[0.0, 0.0], [2.0, 5000.0], [10.0, 5000.0]]},
            hoist={"speed": [[0.0, 0.0], [1.0, 0.0], [1.5, -0.1], [7.5, -0.1], [8.0, 0.0]]},
            wind={
                "mean_speed": 5.0,
                "direction": math.pi / 4.0,
                "turbulence": "davenport",
                "intensity": 0.1,
            },
        ),
    ]


@dataclass(frozen=True)
class Agreement:
    """How closely two runs of one scenario agree.

    Attributes
    ----------
    scenario
        Its name.
    wheel_load
        Per wheel, RMS difference outside impact transients relative to the nominal load [-].
    wheel_load_all
        The same over every sample [-].
    wheel_load_max
        Per wheel, largest difference relative to the nominal load, every sample [-].
    transient
        Fraction of the samples left out as impact transients [-].
    lateral_offset, theta, phi
        RMS differences [m], [rad], [rad].
    """

    scenario: str
    wheel_load: dict[str, float]
    wheel_load_all: dict[str, float]
    wheel_load_max: dict[str, float]
    transient: float
    lateral_offset: float
    theta: float
    phi: float


def transients(a: RunResult, b: RunResult, window: float = TRANSIENT_WINDOW) -> np.ndarray:
    """Samples within ``window`` of a wheel leaving or meeting its rail in either run."""
    t = a.time
    events = []
    for run in (a, b):
        for w in WHEELS:
            touching = run[f"wheel_load_{w}"] > LOAD_FLOOR
            events.append(t[1:][touching[1:] != touching[:-1]])
    times = np.concatenate(events)
    mask = np.zeros(t.size, dtype=bool)
    for event in times:
        mask |= np.abs(t - event) <= window
    return mask


def agreement(reduced: RunResult, prototype: RunResult) -> Agreement:
    """The agreement of a reduced-model run and a prototype run of one scenario."""
    if reduced.time.shape != prototype.time.shape or not np.allclose(reduced.time, prototype.time):
        raise ValueError("the two runs are not on the same time grid")
    skip = transients(reduced, prototype)
    keep = ~skip if (~skip).any() else np.ones_like(skip)
    rel, rel_all, rel_max = {}, {}, {}
    for w in WHEELS:
        name = f"wheel_load_{w}"
        diff = (prototype[name] - reduced[name]) / reduced.nominal_wheel_load[w]
        rel[w] = _rms(diff[keep])
        rel_all[w] = _rms(diff)
        rel_max[w] = float(np.max(np.abs(diff)))

    def channel(name: str) -> float:
        return _rms(prototype[name] - reduced[name])

    return Agreement(
        scenario=reduced.scenario.name,
        wheel_load=rel,
        wheel_load_all=rel_all,
        wheel_load_max=rel_max,
        transient=float(skip.mean()),
        lateral_offset=channel("lateral_offset"),
        theta=channel("theta"),
        phi=channel("phi"),
    )


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


PORTAL_SCENARIOS: tuple[str, ...] = ("portal-traverse", "portal-crosswind", "portal-storm-rails")
"""The built-in whole-crane scenarios of the portal's cross-check."""


def portal_scenarios() -> list[Scenario]:
    """The whole-crane scenarios: the trolley traversing the span with the 20 t gate in calm
    air, a crosswind on the parked portal, a storm along the rails on brakes and clamps (the
    scenario files ``portal-*.toml`` say more)."""
    return [load_scenario(name) for name in PORTAL_SCENARIOS]


def nominal_corner_loads(crane: CraneSpec, scenario: Scenario) -> dict[str, float]:
    """Static corner loads at rest, no wind, the trolley where the scenario starts it with its
    load hanging [N]."""
    ga, tr = crane.gantry, crane.trolley
    g = crane.environment.gravity
    hung = payload_mass(crane, scenario) * g
    x0 = scenario.trolley.position0
    moment_x = tr.mass * g * (x0 + tr.cm_offset_x) + hung * (x0 + tr.sheave_offset_x)
    moment_y = tr.mass * g * tr.cm_offset_y + hung * tr.sheave_offset_y
    weight = ga.mass * g + tr.mass * g + hung
    loads = static_corner_loads(ga.span, ga.base, weight, moment_x, moment_y)
    return dict(zip(CORNERS, loads.tolist(), strict=True))


def corner_statics(run: RunResult, sway_inertia: bool = True) -> np.ndarray:
    """Closed-form quasi-static corner loads (A1, A2, B1, B2) of a run, ``(n, 4)`` [N].

    The rigid portal on four equal supports (:func:`static_corner_loads`) under the loads
    the run itself reports, sample by sample: the structure's weight at its centre; the
    trolley's where it stands, with its inertia along the girder at its centre of mass; the
    swaying frame's inertia from the sway channels (``I psi''`` about the hinges and the
    shear at their height, ``psi`` the sway over the hinges' height below the girder); the
    rope's pull at the drum (its tension along the measured swing angles); the wind's drag
    ``C q A`` on the structure and the trolley at their centres of pressure (the gust of the
    ``wind_speed`` channel, still air at the bodies); the gantry's end buffer at its height.
    Left out: the base's rocking inertia, the P-delta of the sway. ``sway_inertia=False``
    leaves out the frame's inertia too: plain quasi-statics, whose difference from the run is
    the portal's dynamic response.
    """
    crane, sc = run.crane, run.scenario
    ga, tr, ae = crane.gantry, crane.trolley, crane.aerodynamics
    g = crane.environment.gravity
    h = ga.rail_height
    x = run["trolley_x"]
    tension, theta, phi = run["rope_tension"], run["theta"], run["phi"]
    down = tension * np.cos(theta) * np.cos(phi)
    pull_x = tension * np.sin(theta) * np.cos(phi)
    pull_y = tension * np.sin(phi)
    # the wind channel is the gust at the girder; the structure's at its centres of pressure
    at_rail = speed_factor(ae.height_profile, h, ae.reference_height, ae.profile_exponent)
    gust = run["wind_speed"] / at_rail
    ux, uy = gust * math.cos(sc.wind.direction), gust * math.sin(sc.wind.direction)

    def drag(area: float, u: np.ndarray) -> np.ndarray:
        return 0.5 * ae.air_density * area * u * np.abs(u)

    def factor(height: float) -> float:
        return speed_factor(ae.height_profile, height, ae.reference_height, ae.profile_exponent)

    cg = ae.drag_coefficient_gantry
    ct = ae.drag_coefficient_trolley
    f_gx = drag(cg * ga.windward_area_x, ux * factor(ga.cp_height_x))
    f_gy = drag(cg * ga.windward_area_y, uy * factor(ga.cp_height_y))
    f_tx = drag(ct * tr.windward_area_x, ux * at_rail)
    f_ty = drag(ct * tr.windward_area_y, uy * at_rail)
    m_t = tr.mass
    moment_x = (
        m_t * g * (x + tr.cm_offset_x)
        + down * (x + tr.sheave_offset_x)
        + f_gx * ga.cp_height_x
        + f_tx * (h + tr.cp_height)
        + pull_x * (h + tr.sheave_height)
        - m_t * run["trolley_accel"] * (h + tr.cm_height)
    )
    buffer = 0.0 if ga.buffer is None else ga.buffer.height
    pos = run["gantry_y"]
    mid = 0.0 if ga.travel_range is None else 0.5 * sum(ga.travel_range)
    # a buffer pushes the gantry back from the end it has reached
    push = -np.sign(pos - mid) * run["buffer_force_gantry"]
    moment_y = (
        m_t * g * tr.cm_offset_y
        + down * tr.sheave_offset_y
        + f_gy * ga.cp_height_y
        + f_ty * (h + tr.cp_height)
        + pull_y * (h + tr.sheave_height)
        + push * buffer
    )
    # the swaying frame's inertia (legs, girder, trolley turning on the hinges, rate of the
    # sway channel twice differentiated) and the shear it puts on the base at the hinges
    lay = portal_layout(crane)
    hinges = sway_hinges(crane, lay)
    arm = lay.rail_height - lay.hinge_height
    for axis in ("x", "y") if sway_inertia else ():
        hinge = hinges[axis]
        angle = run[f"gantry_sway_{axis}"] / arm
        accel = np.gradient(np.gradient(angle, run.time), run.time)
        inertial = (hinge.inertia + lay.hinge_height * hinge.weight_moment / g) * accel
        if axis == "x":
            moment_x = moment_x - inertial
        else:
            moment_y = moment_y - inertial
    weight = (ga.mass + m_t) * g + down
    a2, b2 = (ga.span / 2.0) ** 2, (ga.base / 2.0) ** 2
    corners = CORNER_SIGNS * np.array([ga.span / 2.0, ga.base / 2.0])
    return (
        weight[:, None] / 4.0
        + moment_x[:, None] * corners[:, 0] / (4.0 * a2)
        + moment_y[:, None] * corners[:, 1] / (4.0 * b2)
    )


@dataclass(frozen=True)
class PortalAgreement:
    """How closely two sets of corner loads of one scenario agree.

    Attributes
    ----------
    scenario
        Its name.
    corner_load
        Per corner, RMS difference relative to its nominal load (:func:`nominal_corner_loads`)
        [-].
    corner_load_max
        Per corner, largest difference relative to its nominal load [-].
    change
        Per corner, the largest change of the first set's load from its nominal [-]: the
        scale of what the scenario does to the corners.
    """

    scenario: str
    corner_load: dict[str, float]
    corner_load_max: dict[str, float]
    change: dict[str, float]


def portal_agreement(
    run: RunResult, other: RunResult | np.ndarray, nominal: dict[str, float] | None = None
) -> PortalAgreement:
    """The agreement of ``run``'s corner loads with ``other``'s: a run of the same scenario on
    the other model, or corner loads ``(n, 4)`` such as :func:`corner_statics`."""
    nominal = nominal if nominal is not None else nominal_corner_loads(run.crane, run.scenario)
    mine = np.column_stack([run[f"gantry_load_{c}"] for c in CORNERS])
    if isinstance(other, RunResult):
        if other.time.shape != run.time.shape or not np.allclose(other.time, run.time):
            raise ValueError("the two runs are not on the same time grid")
        theirs = np.column_stack([other[f"gantry_load_{c}"] for c in CORNERS])
    else:
        theirs = np.asarray(other, dtype=float)
    rel, rel_max, change = {}, {}, {}
    for i, c in enumerate(CORNERS):
        diff = (mine[:, i] - theirs[:, i]) / nominal[c]
        rel[c] = _rms(diff)
        rel_max[c] = float(np.max(np.abs(diff)))
        change[c] = float(np.max(np.abs(mine[:, i] / nominal[c] - 1.0)))
    return PortalAgreement(run.scenario.name, rel, rel_max, change)
