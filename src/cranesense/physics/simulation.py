"""Running the reduced-order model: a scenario on a crane with a solver.

``Simulation(scenario, crane=None, solver=None)`` fills what is missing from defaults (the
``hydropower-150t`` preset, :class:`~cranesense.physics.integrators.RK4`) and never changes what
it was given. ``simulate_batch`` runs many scenarios in one compiled loop. SI units.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cranesense.physics import model as m
from cranesense.physics.integrators import RK4, ScipyReference
from cranesense.physics.swing import SWING_VARIANTS
from cranesense.physics.trolley import bilateral_compliance, static_wheel_loads, wheel_offsets
from cranesense.physics.wind import gust_series, speed_factor
from cranesense.spec import WHEELS, Buffer, CraneSpec, Scenario, check_fits, load_crane

INPUT_STEP = 0.01
"""Sampling step of the input profiles and the gusty wind [s]; linear in between."""

Solver = RK4 | ScipyReference


class SimulationError(RuntimeError):
    """The integration diverged (non-finite state)."""


@dataclass(frozen=True)
class Setup:
    """The numeric form of one (crane, scenario) pair: parameters, inputs, initial state."""

    params: np.ndarray
    inputs: np.ndarray
    state0: np.ndarray
    nominal_wheel_load: dict[str, float]


def payload_mass(crane: CraneSpec, scenario: Scenario) -> float:
    """Everything on the rope: the gate and the lifting beam [kg]."""
    return scenario.payload.mass + crane.hoist.lifting_beam_mass


def nominal_wheel_loads(crane: CraneSpec, scenario: Scenario) -> dict[str, float]:
    """Static wheel loads at rest on level rails, no wind, the scenario's load hanging [N]."""
    return nominal_wheel_loads_for(crane, payload_mass(crane, scenario))


def nominal_wheel_loads_for(crane: CraneSpec, hoisted_mass: float) -> dict[str, float]:
    """Static wheel loads at rest on level rails, no wind, ``hoisted_mass`` on the rope [N]."""
    tr = crane.trolley
    x, y = wheel_offsets(tr.wheelbase, tr.rail_gauge, tr.cm_offset_x, tr.cm_offset_y)
    g = crane.environment.gravity
    hung = hoisted_mass * g
    loads, _ = static_wheel_loads(
        crane.wheels.stiffness,
        x,
        y,
        vertical_force=tr.mass * g + hung,
        pitch_moment=-(tr.sheave_offset_x - tr.cm_offset_x) * hung,
        roll_moment=-(tr.sheave_offset_y - tr.cm_offset_y) * hung,
    )
    return dict(zip(WHEELS, loads.tolist(), strict=True))


def build(crane: CraneSpec, scenario: Scenario) -> Setup:
    """Parameters, input table and initial state of one run.

    Raises
    ------
    SpecError
        Where the scenario asks what the crane cannot (see :func:`cranesense.spec.check_fits`).
    """
    check_fits(crane, scenario)
    tr, wh, ga, ho, ae = crane.trolley, crane.wheels, crane.gantry, crane.hoist, crane.aerodynamics
    g = crane.environment.gravity
    mp = payload_mass(crane, scenario)
    x, y = wheel_offsets(tr.wheelbase, tr.rail_gauge, tr.cm_offset_x, tr.cm_offset_y)
    k = wh.stiffness
    p = np.zeros(m.NPARAM)
    p[m.M_T], p[m.M_G], p[m.M_P], p[m.GRAV] = tr.mass, ga.mass, mp, g
    p[m.I_PITCH], p[m.I_ROLL], p[m.HC] = tr.inertia_pitch, tr.inertia_roll, tr.cm_height
    p[m.XS_REL] = tr.sheave_offset_x - tr.cm_offset_x
    p[m.YS_REL] = tr.sheave_offset_y - tr.cm_offset_y
    p[m.HS_REL] = tr.sheave_height - tr.cm_height
    p[m.HCP_REL] = tr.cp_height - tr.cm_height
    p[m.R_W], p[m.ADH], p[m.CRR] = tr.wheel_radius, tr.adhesion, tr.rolling_resistance
    p[m.MU_LAT], p[m.K_LAT] = tr.lateral_friction, wh.lateral_stiffness
    p[m.C_LAT] = 2.0 * wh.damping_ratio * np.sqrt(wh.lateral_stiffness * tr.mass)
    p[m.K_W] = k
    p[m.C_W] = 2.0 * wh.damping_ratio * np.sqrt(k * tr.mass / 4.0)
    p[m.CLR], p[m.K_F] = wh.flange_clearance, wh.flange_stiffness
    p[m.C_F] = 2.0 * wh.damping_ratio * np.sqrt(wh.flange_stiffness * tr.mass)
    p[m.R_G], p[m.ADH_G], p[m.DRV_FRAC_G] = ga.wheel_radius, ga.adhesion, ga.driven_fraction
    p[m.CRR_G] = ga.rolling_resistance
    p[m.HALF_RHO] = 0.5 * ae.air_density
    area_x = crane.gate.area_x if scenario.payload.area_x is None else scenario.payload.area_x
    area_y = crane.gate.area_y if scenario.payload.area_y is None else scenario.payload.area_y
    if scenario.payload.mass <= 0.0:
        area_x = area_y = 0.0  # no gate on the beam
    p[m.CA_TX] = ae.drag_coefficient_trolley * tr.windward_area_x
    p[m.CA_TY] = ae.drag_coefficient_trolley * tr.windward_area_y
    p[m.CA_PX] = ae.drag_coefficient_gate * (area_x + ho.lifting_beam_area_x)
    p[m.CA_PY] = ae.drag_coefficient_gate * (area_y + ho.lifting_beam_area_y)
    p[m.CA_GY] = ae.drag_coefficient_gantry * ga.windward_area_y
    p[m.WCOS], p[m.WSIN] = np.cos(scenario.wind.direction), np.sin(scenario.wind.direction)
    # trolley and hoisted load at the girder's height, as before the portal
    p[m.WFACTOR] = speed_factor(
        ae.height_profile, ga.rail_height, ae.reference_height, ae.profile_exponent
    )
    p[m.BRAKE_T] = 1.0 if scenario.trolley.brake else 0.0
    p[m.BRAKE_G] = 1.0 if scenario.gantry.brake else 0.0
    _carriages(p, crane, scenario, mp)
    p[m.VARIANT] = SWING_VARIANTS[scenario.model.swing]
    p[m.L_MIN] = 0.5
    p[m.TORQUE_ARM] = ho.drum_radius / ho.reeving
    p[m.N_DRIVEN] = len(tr.driven_wheels)
    p[m.V_EPS] = 0.01
    p[m.V_MAX], p[m.V_MAX_G] = tr.max_speed, ga.max_speed
    settlement = np.array([scenario.track.of(w) for w in WHEELS])
    p[m.WX0 : m.WX0 + 4] = x
    p[m.WY0 : m.WY0 + 4] = y
    p[m.SETTLE0 : m.SETTLE0 + 4] = settlement
    p[m.DRIVEN0 : m.DRIVEN0 + 4] = [1.0 if w in tr.driven_wheels else 0.0 for w in WHEELS]
    p[m.BRAKED0 : m.BRAKED0 + 4] = [1.0 if w in tr.brakes else 0.0 for w in WHEELS]
    p[m.KINV0 : m.KINV0 + 9] = bilateral_compliance(k, x, y).ravel()

    n_in = int(np.ceil(scenario.duration / INPUT_STEP)) + 2
    t_in = np.arange(n_in) * INPUT_STEP
    u = np.empty((m.NINPUT, n_in))
    u[m.U_TROLLEY_TORQUE] = scenario.trolley.torque(t_in)
    u[m.U_GANTRY_TORQUE] = scenario.gantry.torque(t_in)
    u[m.U_HOIST_SPEED] = scenario.hoist.speed(t_in)
    u[m.U_HOIST_ACCEL] = np.gradient(u[m.U_HOIST_SPEED], INPUT_STEP)
    wind = scenario.wind
    u[m.U_WIND] = gust_series(
        wind.turbulence,
        t_in,
        wind.mean_speed(t_in),
        wind.intensity,
        scenario.seed,
        height=ga.rail_height,
        paper_bandwidth=wind.paper_bandwidth,
    )

    pl = scenario.payload
    s0 = np.zeros(m.NSTATE)
    s0[m.X], s0[m.XD] = scenario.trolley.position0, scenario.trolley.speed0
    s0[m.Y], s0[m.YD] = scenario.gantry.position0, scenario.gantry.speed0
    s0[m.TH], s0[m.THD], s0[m.PH], s0[m.PHD] = pl.theta0, pl.theta_rate0, pl.phi0, pl.phi_rate0
    s0[m.L] = pl.rope_length
    s0[m.PIN] = 1.0 if p[m.PIN_F] > 0.0 else 0.0
    # start seated: static equilibrium under the weight and the hanging load
    hung = mp * g * np.cos(pl.theta0) * np.cos(pl.phi0)
    seated, body = static_wheel_loads(
        k,
        x,
        y,
        vertical_force=tr.mass * g + hung,
        pitch_moment=-p[m.XS_REL] * hung,
        roll_moment=-p[m.YS_REL] * hung,
        settlement=settlement,
    )
    s0[m.W], s0[m.PITCH], s0[m.ROLL] = body
    if ga.has_portal:
        _portal(p, s0, crane, seated, x + scenario.trolley.position0, y)
    else:
        p[m.WF_GY] = p[m.WFACTOR]  # the gantry's wind as before the portal
    return Setup(p, u, s0, nominal_wheel_loads(crane, scenario))


def sway_mass(crane: CraneSpec) -> float:
    """Mass of the swaying girder lump with the trolley on it [kg] (physics/portal.py)."""
    ga = crane.gantry
    if not ga.has_portal:
        raise ValueError(f"crane {crane.name!r} has no portal (gantry.span and the rest)")
    return ga.mass * ga.cm_height / ga.rail_height + crane.trolley.mass


def _portal(
    p: np.ndarray,
    s0: np.ndarray,
    crane: CraneSpec,
    wheel_loads: np.ndarray,
    wheel_x: np.ndarray,
    wheel_y: np.ndarray,
) -> None:
    """The portal into the parameter row, and its seated state under the trolley's loads."""
    ga, ae = crane.gantry, crane.aerodynamics
    g = crane.environment.gravity
    a, b, h = ga.span / 2.0, ga.base / 2.0, ga.rail_height
    p[m.PORTAL] = 1.0
    p[m.HALF_SPAN], p[m.HALF_BASE], p[m.H_RAIL] = a, b, h
    p[m.K_C] = ga.corner_stiffness
    p[m.C_C] = 2.0 * ga.corner_damping_ratio * np.sqrt(ga.corner_stiffness * ga.mass / 4.0)
    # the structure's mass at the corners' levers (legs and sill beams); the girder's share
    # of the rigid rotation rides with the sway lump, which is far softer than the supports
    p[m.I_GX], p[m.I_GY] = ga.mass * a * a, ga.mass * b * b
    m_sw = sway_mass(crane)
    p[m.M_SW] = m_sw
    for freq, zeta, kk, cc in (
        (ga.sway_frequency_x, ga.sway_damping_x, m.K_SX, m.C_SX),
        (ga.sway_frequency_y, ga.sway_damping_y, m.K_SY, m.C_SY),
    ):
        omega = 2.0 * np.pi * freq
        p[kk], p[cc] = m_sw * omega * omega, 2.0 * zeta * m_sw * omega
    p[m.SHARE_GX], p[m.SHARE_GY] = ga.cp_height_x / h, ga.cp_height_y / h
    p[m.CA_GX] = ae.drag_coefficient_gantry * ga.windward_area_x
    for height, idx in ((ga.cp_height_x, m.WF_GX), (ga.cp_height_y, m.WF_GY)):
        p[idx] = speed_factor(ae.height_profile, height, ae.reference_height, ae.profile_exponent)
    p[m.HB_G] = 0.0 if ga.buffer is None else ga.buffer.height
    # seated: N_c = -k z_c on all four, the loads of static_corner_loads
    total = ga.mass * g + float(np.sum(wheel_loads))
    k = ga.corner_stiffness
    s0[m.GW] = -total / (4.0 * k)
    s0[m.GTX] = float(np.sum(wheel_x * wheel_loads)) / (4.0 * k * a * a)
    s0[m.GTY] = float(np.sum(wheel_y * wheel_loads)) / (4.0 * k * b * b)


def on_open_rails(crane: CraneSpec) -> CraneSpec:
    """The crane with rails without ends (no travel ranges, no buffers met).

    For questions about wind and drive wherever on its rails the crane stands (the look-ahead,
    the envelope): a run from mid-span would otherwise end at the buffers only because of
    where it started.
    """
    return crane.with_values(trolley={"travel_range": None}, gantry={"travel_range": None})


UNBOUNDED = 1.0e30
"""Travel limit of a carriage without a travel range [m]."""
STOP_DAMPING = 0.05
"""Damping ratio of an end stop (steel on steel)."""


def holding_forces(
    crane: CraneSpec, scenario: Scenario, hoisted_mass: float
) -> tuple[float, float]:
    """The gantry's static hold and its sliding friction along its rails [N].

    Braked wheels (``braked_fraction`` of the crane's weight times the adhesion, or the
    kinetic friction when sliding, both times the rail's ``adhesion_factor``) and, where
    engaged, the rail clamps. Clamp pads sliding lose hold in the ratio of kinetic to static
    friction, as the wheels (assumed); the rail's wetness is not applied to the clamps'
    serrated pads, which bite into the rail head.
    """
    ga = crane.gantry
    factor = scenario.track.adhesion_factor
    weight = (crane.trolley.mass + ga.mass + hoisted_mass) * crane.environment.gravity
    hold = slide = 0.0
    if scenario.gantry.brake:
        hold += ga.adhesion * factor * ga.brakes * weight
        slide += ga.kinetic_friction * factor * ga.brakes * weight
    if scenario.gantry.rail_clamps:
        clamps = ga.clamp_count * ga.clamp_force
        hold += clamps
        slide += clamps * (ga.kinetic_friction / ga.adhesion if ga.adhesion > 0 else 0.0)
    return hold, slide


def _carriages(p: np.ndarray, crane: CraneSpec, scenario: Scenario, hoisted_mass: float) -> None:
    """Brakes, clamps, pin, travel ranges and buffers into the parameter row."""
    tr, ga = crane.trolley, crane.gantry
    factor = scenario.track.adhesion_factor
    p[m.MU_HOLD_T] = tr.adhesion * factor
    p[m.MU_SLIDE_T] = tr.kinetic_friction * factor
    p[m.HOLD_G], p[m.SLIDE_G] = holding_forces(crane, scenario, hoisted_mass)
    p[m.PIN_F] = ga.storm_pin_force if scenario.gantry.storm_pin else 0.0
    p[m.HB_REL] = 0.0 if tr.buffer is None else tr.buffer.height - tr.cm_height
    for travel, buf, mass, idx in (
        (
            tr.travel_range,
            tr.buffer,
            tr.mass,
            (m.X_LO, m.X_HI, m.KB_T, m.CB_T, m.STROKE_T, m.KS_T, m.CS_T),
        ),
        (
            ga.travel_range,
            ga.buffer,
            tr.mass + ga.mass,
            (m.Y_LO, m.Y_HI, m.KB_G, m.CB_G, m.STROKE_G, m.KS_G, m.CS_G),
        ),
    ):
        lo, hi, kb, cb, stroke, ks, cs = idx
        p[lo], p[hi] = (-UNBOUNDED, UNBOUNDED) if travel is None else travel
        if buf is None:  # straight onto the end stop
            p[kb] = p[cb] = p[stroke] = 0.0
            p[ks] = Buffer.model_fields["stop_stiffness"].default
        else:
            p[kb], p[cb], p[stroke], p[ks] = (
                buf.stiffness,
                buf.damping,
                buf.stroke,
                buf.stop_stiffness,
            )
        p[cs] = 2.0 * STOP_DAMPING * np.sqrt(p[ks] * mass)


@dataclass
class RunResult:
    """The output channels of one run and what produced them."""

    channels: dict[str, np.ndarray]
    crane: CraneSpec
    scenario: Scenario
    nominal_wheel_load: dict[str, float]
    solver: str
    model: str = "reduced"
    extra: dict[str, str] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.channels[name]

    @property
    def time(self) -> np.ndarray:
        return self.channels["time"]

    def wheel_loads(self) -> np.ndarray:
        """Wheel loads, shape ``(n, 4)`` in FL, FR, RL, RR order [N]."""
        return np.column_stack([self.channels[f"wheel_load_{w}"] for w in WHEELS])


class Simulation:
    """One scenario on one crane.

    Parameters
    ----------
    scenario
        What to run.
    crane
        The crane; default the scenario's ``crane`` preset or ``hydropower-150t``.
    solver
        :class:`RK4` (default) or :class:`ScipyReference`.
    """

    def __init__(
        self, scenario: Scenario, crane: CraneSpec | None = None, solver: Solver | None = None
    ) -> None:
        self.scenario = scenario
        self.crane = crane if crane is not None else load_crane(scenario.crane)
        self.solver = solver if solver is not None else RK4()

    def solve(self, progress: Callable[[float], None] | None = None) -> RunResult:
        """Run it; ``progress`` is called with the fraction done."""
        return simulate_batch([self.scenario], self.crane, self.solver, progress=progress)[0]


def simulate(
    scenario: Scenario,
    crane: CraneSpec | None = None,
    solver: Solver | None = None,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Run one scenario (see :class:`Simulation`)."""
    return Simulation(scenario, crane, solver).solve(progress)


def simulate_batch(
    scenarios: list[Scenario],
    crane: CraneSpec | None = None,
    solver: Solver | None = None,
    raise_on_failure: bool = True,
    progress: Callable[[float], None] | None = None,
) -> list[RunResult]:
    """Run many scenarios on one crane in one compiled loop.

    Scenarios of different output rates run in separate groups; shorter ones are cut from
    the longest; ``progress`` restarts for each group. A diverged run raises
    :class:`SimulationError` unless ``raise_on_failure`` is false, in which case its channels
    hold NaN from the failure on. With :class:`RK4` the channels are views into one array
    per group (each channel of a run contiguous), not copies.
    """
    crane = crane if crane is not None else load_crane()
    solver = solver if solver is not None else RK4()
    results: list[RunResult | None] = [None] * len(scenarios)
    by_rate: dict[float, list[int]] = {}
    for i, sc in enumerate(scenarios):
        by_rate.setdefault(sc.output_rate, []).append(i)
    for rate, idx in by_rate.items():
        setups = [build(crane, scenarios[i]) for i in idx]
        duration = max(scenarios[i].duration for i in idx)
        n_in = max(s.inputs.shape[1] for s in setups)
        inputs = np.stack([_pad(s.inputs, n_in) for s in setups])
        params = np.stack([s.params for s in setups])
        y0 = np.stack([s.state0 for s in setups])
        out, failed = solver.integrate(
            y0, params, inputs, INPUT_STEP, duration, rate, progress=progress
        )
        for j, i in enumerate(idx):
            sc = scenarios[i]
            n = int(np.floor(sc.duration * rate + 1e-9)) + 1
            if failed[j] >= 0 and raise_on_failure:
                raise SimulationError(
                    f"scenario {sc.name!r} diverged at t = {failed[j]:.3f} s (non-finite state)"
                )
            channels = {
                name: np.ascontiguousarray(out[j, :n, c]) for c, name in enumerate(m.CHANNELS)
            }
            results[i] = RunResult(
                channels=channels,
                crane=crane,
                scenario=sc,
                nominal_wheel_load=setups[j].nominal_wheel_load,
                solver=type(solver).__name__,
            )
    return [r for r in results if r is not None]


def _pad(u: np.ndarray, n: int) -> np.ndarray:
    if u.shape[1] == n:
        return u
    return np.concatenate([u, np.repeat(u[:, -1:], n - u.shape[1], axis=1)], axis=1)
