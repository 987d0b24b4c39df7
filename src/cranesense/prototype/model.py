"""One (crane, scenario) pair as a compiled, calibrated MuJoCo model with its inputs.

The inputs (drive torques, hoist speed, the gusty wind) are the reduced model's own input table
(:func:`cranesense.physics.simulation.build`), so that both models see the same gusts.

Contact calibration. A contact with the direct ``solref = (-S, -B)`` and a constant impedance
``d`` obeys ``f = (a_ref - a) / R`` with ``a_ref = -(B v + S r) / d`` and
``R = (1 - d) / d * diagA`` (``diagA`` MuJoCo's effective inverse mass, from the model's initial
configuration, whatever the pose). At rest that is a spring of stiffness ``S / (d R)``; moving,
a spring-damper ``S / (d R)``, ``B / (d R)`` plus an added mass ``1 / R`` along the normal.
``S`` and ``B`` are therefore set from the ``R`` MuJoCo computes, so that every wheel has the
spec's stiffness and the reduced model's damping, and every flange guide a quarter of the
flange's, and every portal corner the spec's ``corner_stiffness`` with the reduced model's
damping. The added mass is the price of the constraint's implicitness: it lowers the heave and
pitch frequencies by ``sqrt(m / (m + sum(1 / R)))`` and with them the peaks of landing impacts
(:attr:`PrototypeOptions.impedance`).

Why the wheel-rail contacts are frictionless. MuJoCo's friction rows have no position term:
below the friction limit a contact creeps, and the creep is small only if the rows are stiff.
Stiff rows, though, make a *sliding* contact (a skidding wheel, a wheel landing with slip) push
harder than its penetration, by up to 30% of the load measured here at 2.5 m/s of slip, which
lifts wheels; soft rows let the trolley coast over its wheels for half a second. So rolling is
an equality (wheel angle = travel / r) through which the drives' torque reaches the rails,
limited to each driven wheel's adhesion ``mu N r`` by the drive itself (the reduced model's
traction clip), and each wheel's lateral friction is a dry-friction constraint on its lateral
motion that saturates at ``mu_lat N``, behind the wheel's lateral spring: the reduced model's
elastic-then-sliding lateral friction.

Brakes. A braked carriage's travel joint has a dry friction (``dof_frictionloss``, a nearly
hard friction row) whose limit is set at every chunk: on the trolley the static coefficient
times the braked wheels' loads while it stands, falling to the kinetic one as it slides faster
(:data:`STRIBECK_SPEED`; both times the rail's ``adhesion_factor``); on the gantry, whose
weight on its rails is constant in this model, the brakes' share of the weight times the same
coefficients, plus the rail clamps and, until it shears, the storm pin. A carriage stands
while its speed at the chunk's start is below :data:`STANDING_SPEED`; the pin shears the
first time the gantry is found moving with it engaged, which it can only do once the load has
passed the pin's force. The brake force is the friction row's force, read back from MuJoCo at
every output sample.

End buffers are tendon limits (:mod:`cranesense.prototype.mjcf`), calibrated like the contacts:
``S = k d R``, ``B = c d R`` with ``R`` MuJoCo's regulariser of the limit row.

The portal (on a crane file with one) starts seated under its loads and the run's first wind
(:meth:`PrototypeModel._seated_portal`); the wind on the structure is applied on the swaying
frame at the spec's centres of pressure, relative to the frame's motion there.

SI units: m, s, kg, N, N*m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from cranesense.physics import model as rm
from cranesense.physics.simulation import INPUT_STEP, Setup, build
from cranesense.physics.wind import speed_factor
from cranesense.prototype.mjcf import STOP_DAMPING_RATIO, generate_mjcf, payload_geometry
from cranesense.prototype.options import PrototypeOptions
from cranesense.prototype.portal import portal_layout, static_corner_loads, sway_hinges
from cranesense.spec import WHEELS, Buffer, CraneSpec, Scenario
from cranesense.spec.crane import CORNERS

SPEED_BAND = 0.02
"""Overspeed, as a fraction of the rated speed, over which the inverter takes all torque back
(the reduced model's :func:`~cranesense.physics.model.drive_torque`)."""
FEEDBACK_STEPS = 20
"""Steps between two feedbacks of the motion (wind, adhesion and friction limits): a run is
stepped in chunks of this many steps (:mod:`cranesense.prototype.simulation`)."""
MAX_ROPE_OMEGA_DT = 0.5
"""Cap on the payload's bounce frequency times the step: the rope's stiffness is explicit."""
STRIBECK_SPEED = 0.01
"""Sliding speed over which a brake's friction falls from static to kinetic [m/s] (the
Stribeck curve ``mu_k + (mu_s - mu_k) exp(-(v / v_s)^2)`` of the LuGre model, Canudas de Wit
et al. 1995), taken at each chunk's start."""
STANDING_SPEED = 1.0e-4
"""A braked carriage slower than this at a chunk's start stands: its brakes hold with the static
coefficient [m/s] (a held brake creeps at well under a micrometre per second)."""
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_XFRC_APPLIED.value
TRAVEL_JOINTS = {"trolley": "trolley_x", "gantry": "gantry_y"}
_FRICTION_DOF = mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF.value
_LIMIT_TENDON = mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON.value


class CalibrationError(RuntimeError):
    """The contact calibration found an unexpected contact layout."""


@dataclass(frozen=True)
class Calibration:
    """What the contacts were calibrated to, and MuJoCo's regularisers ``R`` they came from.

    Stiffness [N/m] and damping [N*s/m] per wheel and per flange guide.
    """

    wheel_stiffness: float
    wheel_damping: float
    flange_stiffness: float
    flange_damping: float
    wheel_R: np.ndarray
    flange_R: np.ndarray
    buffer_R: dict[str, float]
    """Regulariser of each limited buffer and stop tendon's limit row, by tendon name."""
    corner_stiffness: float = 0.0
    corner_damping: float = 0.0
    corner_R: np.ndarray | None = None
    """Regulariser of each portal corner's contact (A1, A2, B1, B2); None without a portal."""


class PrototypeModel:
    """A scenario on a crane as a MuJoCo model: generated, compiled, calibrated, seated.

    Parameters
    ----------
    crane, scenario
        What to model.
    options
        Prototype settings; default :class:`PrototypeOptions`.

    Attributes
    ----------
    model
        The compiled ``MjModel``, its contacts calibrated; :meth:`set_chunk` edits the
        drive, friction and winch settings as the run goes.
    state0
        The ``mjSTATE_FULLPHYSICS`` state at t = 0: seated on the wheels, the rope stretched.
    dt, steps_per_sample
        The step actually used [s] and the steps per output sample.
    """

    def __init__(
        self, crane: CraneSpec, scenario: Scenario, options: PrototypeOptions | None = None
    ) -> None:
        self.crane = crane
        self.scenario = scenario
        self.options = options if options is not None else PrototypeOptions()
        self.setup: Setup = build(crane, scenario)
        self.payload = payload_geometry(crane, scenario)
        self.xml = generate_mjcf(crane, scenario, self.options)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        m = self.model
        self.qadr = {m.joint(j).name: int(m.jnt_qposadr[j]) for j in range(m.njnt)}
        self.vadr = {m.joint(j).name: int(m.jnt_dofadr[j]) for j in range(m.njnt)}
        self.sensor = {
            m.sensor(i).name: slice(int(m.sensor_adr[i]), int(m.sensor_adr[i] + m.sensor_dim[i]))
            for i in range(m.nsensor)
        }
        self.drives = [m.actuator(f"drive_{w}").id for w in crane.trolley.driven_wheels]
        self.gantry_drive = m.actuator("gantry_drive").id
        self.winch = m.actuator("winch").id
        self.grips = [m.tendon(f"grip_{w}").id for w in WHEELS]
        self.travel_dof = {c: int(m.jnt_dofadr[m.joint(j).id]) for c, j in TRAVEL_JOINTS.items()}
        # the gantry's rolling resistance as generated (its joint's friction when unbraked)
        self._gantry_rolling = float(m.dof_frictionloss[self.travel_dof["gantry"]])
        self.body = {name: m.body(name).id for name in ("trolley", "payload", "gantry")}
        self.portal = crane.gantry.has_portal
        if self.portal:
            self.body["frame"] = m.body("leg_A").id
        self.nstate = mujoco.mj_stateSize(m, STATE_SPEC)
        self.ncontrol = mujoco.mj_stateSize(m, CONTROL_SPEC)
        rate = scenario.output_rate
        self.steps_per_sample = max(1, math.ceil(1.0 / (rate * self.options.timestep) - 1e-9))
        self.dt = 1.0 / (rate * self.steps_per_sample)
        m.opt.timestep = self.dt
        self._rope_k = self.rope_stiffness(scenario.payload.rope_length)
        self._inputs()
        self._step_tables()
        self._scratch = mujoco.MjData(m)
        self.reset_holds()
        self.state0 = self._seated_state()
        self.calibration = self._calibrate()

    # ------------------------------------------------------------------ inputs

    def _inputs(self) -> None:
        p, u = self.setup.params, self.setup.inputs
        self.t_in = np.arange(u.shape[1]) * INPUT_STEP
        # rope length from the hoist speed, held at the sheave as the reduced model does
        speed = u[rm.U_HOIST_SPEED].copy()
        length = np.empty_like(speed)
        length[0] = self.scenario.payload.rope_length
        for k in range(1, speed.size):
            if length[k - 1] <= p[rm.L_MIN] and speed[k - 1] < 0.0:
                speed[k - 1] = 0.0
            step = 0.5 * (speed[k - 1] + speed[k]) * INPUT_STEP
            length[k] = max(length[k - 1] + step, min(p[rm.L_MIN], length[k - 1]))
        self.rope_table = length
        self.hoist_table = speed
        # a braked carriage is not driven (its torque has no effect in the reduced model)
        brake_t, brake_g = self.scenario.trolley.brake, self.scenario.gantry.brake
        self.torque_table = np.where(brake_t, 0.0, u[rm.U_TROLLEY_TORQUE])
        self.gantry_table = np.where(brake_g, 0.0, u[rm.U_GANTRY_TORQUE])
        self.wind_table = u[rm.U_WIND] * p[rm.WFACTOR]
        # the structure's wind at its centres of pressure, each at its own height
        ga, ae = self.crane.gantry, self.crane.aerodynamics
        if ga.has_portal:
            self.portal_factor = np.array(
                [
                    speed_factor(ae.height_profile, h, ae.reference_height, ae.profile_exponent)
                    for h in (ga.cp_height_x, ga.cp_height_y)
                ]
            )
            self.portal_drag = ae.drag_coefficient_gantry * np.array(
                [ga.windward_area_x, ga.windward_area_y]
            )

    def interp(self, table: np.ndarray, t: np.ndarray | float) -> np.ndarray:
        """An input table at time(s) ``t`` (linear, held at the ends)."""
        return np.interp(t, self.t_in, table)

    def rope_stiffness(self, length: float) -> float:
        """Axial stiffness of the rope at ``length`` [N/m]: ``EA / l``, within the step's cap."""
        cap = self.payload.mass * (MAX_ROPE_OMEGA_DT / self.dt) ** 2
        return min(self.options.rope_rigidity / max(length, 0.1), cap)

    # ------------------------------------------------------------------ state

    def _seated_state(self) -> np.ndarray:
        sc, tr, m = self.scenario, self.crane.trolley, self.model
        w, pitch, roll = self.setup.state0[[rm.W, rm.PITCH, rm.ROLL]]
        data = mujoco.MjData(m)
        q, v = self.qadr, self.vadr
        data.qpos[q["gantry_y"]] = sc.gantry.position0
        data.qpos[q["trolley_x"]] = sc.trolley.position0
        # the reduced model's heave is the centre of mass's; the joints sit at rail level
        data.qpos[q["trolley_z"]] = w - tr.cm_offset_x * pitch - tr.cm_offset_y * roll
        data.qpos[q["trolley_pitch"]] = pitch
        data.qpos[q["trolley_roll"]] = roll
        # the swing angles are the rope's in the world; the Cardan sits on the tilted trolley
        data.qpos[q["swing_theta"]] = sc.payload.theta0 - pitch
        data.qpos[q["swing_phi"]] = sc.payload.phi0 - roll
        if self.portal:
            for name, value in self._seated_portal().items():
                data.qpos[q[name]] = value
            # the Cardan hangs from the swayed, tilted girder
            data.qpos[q["swing_theta"]] += (
                data.qpos[q["gantry_sway_x"]] + data.qpos[q["gantry_tilt_x"]]
            )
            data.qpos[q["swing_phi"]] += (
                data.qpos[q["gantry_sway_y"]] + data.qpos[q["gantry_tilt_y"]]
            )
        data.qvel[v["gantry_y"]] = sc.gantry.speed0
        data.qvel[v["trolley_x"]] = sc.trolley.speed0
        for wheel in WHEELS:
            data.qvel[v[f"wheel_{wheel}"]] = sc.trolley.speed0 / tr.wheel_radius
        data.qvel[v["swing_theta"]] = sc.payload.theta_rate0
        data.qvel[v["swing_phi"]] = sc.payload.phi_rate0
        # the rope stretched by the tension it starts with, the reduced model's at t = 0 (the
        # winch's target assumes the hanging weight; a swinging load pulling a free trolley
        # hangs on less, and would otherwise start bouncing)
        p, u = self.setup.params, self.setup.inputs
        rate, channels = np.empty(rm.NSTATE), np.empty(rm.NCHANNEL)
        rm.evaluate(0.0, self.setup.state0, p, u, INPUT_STEP, rate, channels, True)
        tension = channels[rm.CHANNELS.index("rope_tension")]
        data.qpos[q["rope_length"]] = (tension - self.payload.mass * p[rm.GRAV]) / self._rope_k
        state = np.empty(self.nstate)
        mujoco.mj_getState(m, data, state, STATE_SPEC)
        return state

    def _seated_portal(self) -> dict[str, float]:
        """The portal at rest under its loads: base heave and tilts on the four corners, the
        frame swayed by the trolley's and load's weight off the hinges' axis [m, rad].

        Statics of :func:`~cranesense.prototype.portal.static_corner_loads` with the
        hinges' weight moments and the wind of the run's first instant on the structure and
        the trolley (a run that starts in a wind starts swayed by it, not ringing from a
        step); the sway and the tilts move the weights, so three times round.
        """
        sc, crane, p = self.scenario, self.crane, self.setup.params
        ga, tr = crane.gantry, crane.trolley
        g = p[rm.GRAV]
        lay = portal_layout(crane)
        hinges = sway_hinges(crane, lay)
        m_t, m_p = tr.mass, self.payload.mass
        x0 = sc.trolley.position0
        at_trolley = np.array([x0 + tr.cm_offset_x, tr.cm_offset_y])
        at_drum = np.array([x0 + tr.sheave_offset_x, tr.sheave_offset_y])
        # the weight the carriage puts off the hinges' axis, and what sways with them
        offset = g * (m_t * at_trolley + m_p * at_drum)
        # the wind of t = 0 on the structure and the trolley (the load starts hanging plumb:
        # its wind reaches the girder as it swings out), about the hinges and the corners
        u = self.setup.inputs[rm.U_WIND][0]
        along = np.array([p[rm.WCOS], p[rm.WSIN]])
        ref = u * along * self.portal_factor
        at_rail = u * along * p[rm.WFACTOR]
        wind_structure = p[rm.HALF_RHO] * self.portal_drag * ref * np.abs(ref)
        wind_trolley = (
            p[rm.HALF_RHO] * np.array([p[rm.CA_TX], p[rm.CA_TY]]) * at_rail * np.abs(at_rail)
        )
        cp = np.array([ga.cp_height_x, ga.cp_height_y])
        cp_trolley = lay.rail_height + tr.cp_height
        wind_ground = wind_structure * cp + wind_trolley * cp_trolley
        offset = offset + wind_ground - (wind_structure + wind_trolley) * lay.hinge_height
        drum_height = lay.rail_height + tr.sheave_height - lay.hinge_height
        carried = np.array([hinges[a].weight_moment for a in "xy"]) + m_p * g * drum_height
        stiffness = np.array([hinges[a].stiffness for a in "xy"])
        weight = (ga.mass + m_t + m_p) * g
        k, a, b = ga.corner_stiffness, ga.span / 2.0, ga.base / 2.0
        tilt = np.zeros(2)
        sway = np.zeros(2)
        for _ in range(3):
            sway = (offset + carried * tilt) / (stiffness - carried)
            moment = g * (m_t * at_trolley + m_p * at_drum) + wind_ground + carried * (sway + tilt)
            loads = static_corner_loads(ga.span, ga.base, weight, moment[0], moment[1])
            tilt = moment / (4.0 * k * np.array([a * a, b * b]))
        return {
            "gantry_z": -float(np.mean(loads)) / k,
            "gantry_tilt_x": float(tilt[0]),
            "gantry_tilt_y": float(tilt[1]),
            "gantry_sway_x": float(sway[0]),
            "gantry_sway_y": float(sway[1]),
        }

    def data_at(self, state: np.ndarray) -> mujoco.MjData:
        """A fresh ``MjData`` in ``state`` with everything up to its sensors computed."""
        data = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, data, state, STATE_SPEC)
        loads = np.array([self.setup.nominal_wheel_load[w] for w in WHEELS])
        for _ in range(2):  # again with the loads of the first pass
            self.set_chunk(data.time, loads)
            step = round(data.time / self.dt)
            data.ctrl[:] = self.controls(step, 1, None)[0, : self.model.nu]
            mujoco.mj_forward(self.model, data)
            loads = self.wheel_loads(data.sensordata)
        return data

    # ------------------------------------------------------------------ calibration

    def _rows(self, data: mujoco.MjData, pair: int) -> np.ndarray:
        m = self.model
        geoms = {int(m.pair_geom1[pair]), int(m.pair_geom2[pair])}
        for i in range(data.ncon):
            c = data.contact[i]
            if {int(c.geom[0]), int(c.geom[1])} == geoms and c.efc_address >= 0:
                return np.arange(c.efc_address, c.efc_address + c.dim)
        raise CalibrationError(f"no contact for pair {m.pair(pair).name!r} in the probe")

    def _probe(self, dy: float) -> mujoco.MjData:
        """The trolley level, shifted sideways by ``dy``, pressed into every rail (``R`` does
        not depend on the pose)."""
        data = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, data, self.state0, STATE_SPEC)
        q = self.qadr
        data.qpos[q["trolley_y"]] += dy
        data.qpos[q["trolley_z"]] = -1e-3 - max(self.scenario.track.of(w) for w in WHEELS)
        data.qpos[q["trolley_pitch"]] = data.qpos[q["trolley_roll"]] = 0.0
        if self.portal:  # and the portal's base pressed into both ground rails
            data.qpos[q["gantry_z"]] = -1e-3
            data.qpos[q["gantry_tilt_x"]] = data.qpos[q["gantry_tilt_y"]] = 0.0
        mujoco.mj_forward(self.model, data)
        return data

    def _calibrate(self) -> Calibration:
        m, p, d = self.model, self.setup.params, self.options.impedance
        k_w, c_w = p[rm.K_W], p[rm.C_W]
        k_f, c_f = p[rm.K_F] / 4.0, p[rm.C_F] / 4.0
        wheel_r = np.empty(4)
        seated = self._probe(0.0)
        for i, w in enumerate(WHEELS):
            pair = m.pair(f"rail_{w}").id
            r_n = seated.efc_R[self._rows(seated, pair)[0]]
            wheel_r[i] = r_n
            m.pair_solref[pair] = (-k_w * d * r_n, -c_w * d * r_n)
        flange_r = []
        shift = self.crane.wheels.flange_clearance + 1e-3
        for dy in (shift, -shift):
            probe = self._probe(dy)
            for w in WHEELS:
                for side in ("in", "out"):
                    pair = m.pair(f"flange_{w}_{side}").id
                    try:
                        r_n = probe.efc_R[self._rows(probe, pair)[0]]
                    except CalibrationError:
                        continue  # this guide touches on the other side
                    flange_r.append(r_n)
                    m.pair_solref[pair] = (-k_f * d * r_n, -c_f * d * r_n)
        if len(flange_r) != 8:
            raise CalibrationError(f"the flange probes touched {len(flange_r)} of 8 guides")
        cal = Calibration(k_w, c_w, k_f, c_f, wheel_r, np.array(flange_r), self._buffers())
        if not self.portal:
            return cal
        # the corners as the reduced model has them: the spec's stiffness, damping a fraction
        # of critical for a quarter of the structure's mass
        ga = self.crane.gantry
        k_c = ga.corner_stiffness
        c_c = 2.0 * ga.corner_damping_ratio * math.sqrt(k_c * ga.mass / 4.0)
        corner_r = np.empty(4)
        for i, c in enumerate(CORNERS):
            pair = m.pair(f"corner_{c}").id
            r_n = seated.efc_R[self._rows(seated, pair)[0]]
            corner_r[i] = r_n
            m.pair_solref[pair] = (-k_c * d * r_n, -c_c * d * r_n)
        return Calibration(
            k_w, c_w, k_f, c_f, wheel_r, np.array(flange_r), cal.buffer_R, k_c, c_c, corner_r
        )

    def buffer_settings(self) -> dict[str, tuple[float, float]]:
        """Stiffness [N/m] and damping [N*s/m] of each limited buffer and stop tendon."""
        tr, ga = self.crane.trolley, self.crane.gantry
        out = {}
        for carriage, spec, mass in (
            ("trolley", tr, tr.mass),
            ("gantry", ga, tr.mass + ga.mass),
        ):
            if spec.travel_range is None:
                continue
            buf = spec.buffer
            k_stop = Buffer.model_fields["stop_stiffness"].default if buf is None else None
            if buf is not None:
                out[f"{carriage}_buffer"] = (buf.stiffness, buf.damping)
                k_stop = buf.stop_stiffness
            out[f"{carriage}_stop"] = (k_stop, 2.0 * STOP_DAMPING_RATIO * math.sqrt(k_stop * mass))
        return out

    def _buffers(self) -> dict[str, float]:
        """Calibrate the buffer and stop limits, both carriages pushed past their stops."""
        m, d = self.model, self.options.buffer_impedance
        settings = self.buffer_settings()
        if not settings:
            return {}
        data = mujoco.MjData(m)
        mujoco.mj_setState(m, data, self.state0, STATE_SPEC)
        for carriage, joint in TRAVEL_JOINTS.items():
            spec = getattr(self.crane, carriage)
            if spec.travel_range is not None:
                stroke = 0.0 if spec.buffer is None else spec.buffer.stroke
                data.qpos[self.qadr[joint]] = spec.travel_range[1] + stroke + 0.01
        mujoco.mj_forward(m, data)
        rows = data.efc_type[: data.nefc] == _LIMIT_TENDON
        out = {}
        for name, (k, c) in settings.items():
            t = m.tendon(name).id
            hit = np.flatnonzero(rows & (data.efc_id[: data.nefc] == t))
            if hit.size != 1:
                raise CalibrationError(f"the buffer probe did not engage {name!r}")
            r = float(data.efc_R[hit[0]])
            out[name] = r
            m.tendon_solref_lim[t] = (-k * d * r, -c * d * r)
        return out

    def static_stiffness(self) -> np.ndarray:
        """Static stiffness of each wheel contact as the model has it, ``S / (d R)`` [N/m]."""
        m, d = self.model, self.options.impedance
        s = np.array([-m.pair_solref[m.pair(f"rail_{w}").id][0] for w in WHEELS])
        return s / (d * self.calibration.wheel_R)

    def corner_static_stiffness(self) -> np.ndarray:
        """Static stiffness of each portal corner (A1, A2, B1, B2), ``S / (d R)`` [N/m]."""
        m, d, cal = self.model, self.options.impedance, self.calibration
        if cal.corner_R is None:
            raise ValueError(f"crane {self.crane.name!r} has no portal")
        s = np.array([-m.pair_solref[m.pair(f"corner_{c}").id][0] for c in CORNERS])
        return s / (d * cal.corner_R)

    def added_mass(self) -> np.ndarray:
        """Mass the soft contact adds along each wheel's normal, ``1 / R`` [kg]."""
        return 1.0 / self.calibration.wheel_R

    # ------------------------------------------------------------------ per chunk

    def set_chunk(self, t: float, loads: np.ndarray) -> None:
        """Drive, friction, brake and winch settings for the chunk of steps around time ``t``.

        ``loads`` are the wheel loads (FL, FR, RL, RR) [N] the chunk starts from; the brakes
        hold as :meth:`update_holds` last found the carriages. The inverter
        of :func:`~cranesense.physics.model.drive_torque` is a speed servo with its torque
        limited to the command, ``clip(K (1.02 v_max - v), -|T|, |T|)`` with
        ``K = |T| / (0.02 v_max)``: each driven wheel's velocity actuator holds that with the
        wheel's share of the torque (the stiff loop is then implicit in the step), within the
        wheel's adhesion ``mu N r``. Each wheel's lateral friction saturates at ``mu_lat N``.
        """
        m, p, tr = self.model, self.setup.params, self.crane.trolley
        share = abs(float(self.interp(self.torque_table, t))) / max(len(self.drives), 1)
        kv = share * tr.wheel_radius / (SPEED_BAND * tr.max_speed)
        for a, w in zip(self.drives, tr.driven_wheels, strict=True):
            m.actuator_gainprm[a, 0] = kv
            m.actuator_biasprm[a, 2] = -kv
            limit = min(share, tr.adhesion * loads[WHEELS.index(w)] * tr.wheel_radius)
            m.actuator_forcerange[a] = (-limit, limit)
        m.tendon_frictionloss[self.grips] = tr.lateral_friction * loads
        self._set_brakes(loads)
        force = abs(float(self.interp(self.gantry_table, t))) / p[rm.R_G]
        weight = (p[rm.M_T] + p[rm.M_P] + p[rm.M_G]) * p[rm.GRAV]
        a = self.gantry_drive
        kv = force / (SPEED_BAND * p[rm.V_MAX_G])
        m.actuator_gainprm[a, 0] = kv
        m.actuator_biasprm[a, 2] = -kv
        limit = min(force, p[rm.ADH_G] * p[rm.DRV_FRAC_G] * weight)
        m.actuator_forcerange[a] = (-limit, limit)
        k = self.rope_stiffness(float(self.interp(self.rope_table, t)))
        self._rope_k = k
        a = self.winch
        m.actuator_gainprm[a, 0] = k
        m.actuator_biasprm[a, 1] = -k
        m.actuator_biasprm[a, 2] = (
            -2.0 * self.options.rope_damping_ratio * math.sqrt(k * self.payload.mass)
        )

    # ------------------------------------------------------------------ brakes

    def reset_holds(self) -> None:
        """A run's start: both carriages standing, the storm pin whole where it is engaged."""
        self.pin_holds = self.scenario.gantry.storm_pin and self.crane.gantry.storm_pin_force > 0
        self.sliding = {"trolley": False, "gantry": False}
        self.speed = {"trolley": 0.0, "gantry": 0.0}
        self._gantry_share = 1.0
        self.holding = False

    def update_holds(self, trolley_speed: float, gantry_speed: float) -> None:
        """Which carriage slides, and whether the pin has sheared, at a chunk's start [m/s]."""
        self.speed = {"trolley": abs(trolley_speed), "gantry": abs(gantry_speed)}
        self.sliding = {c: v >= STANDING_SPEED for c, v in self.speed.items()}
        if self.pin_holds and self.sliding["gantry"]:
            self.pin_holds = False  # it moved: the load has passed the pin's force

    def trolley_hold(self, loads: np.ndarray) -> float:
        """The braked trolley's friction limit [N] under wheel loads ``loads`` (0: no brake)."""
        sc, tr = self.scenario, self.crane.trolley
        if not sc.trolley.brake:
            return 0.0
        mu = self._friction(tr.adhesion, tr.kinetic_friction, "trolley")
        braked = sum(loads[WHEELS.index(w)] for w in tr.brakes)
        return mu * sc.track.adhesion_factor * braked

    def gantry_hold(self) -> float:
        """The gantry's friction limit from brakes, clamps and pin [N] (0: nothing holds).

        Its braked wheels carry ``braked_fraction`` of the whole crane's constant weight. Clamp
        pads, serrated, bite through a wet rail (no ``adhesion_factor``) and, sliding, lose
        hold as the wheels do, in the ratio of kinetic to static friction (assumed).
        """
        sc, ga, p = self.scenario, self.crane.gantry, self.setup.params
        weight = (p[rm.M_T] + p[rm.M_P] + p[rm.M_G]) * p[rm.GRAV]
        mu = self._friction(ga.adhesion, ga.kinetic_friction, "gantry")
        hold = 0.0
        if sc.gantry.brake:
            hold += mu * sc.track.adhesion_factor * ga.brakes * weight
        if sc.gantry.rail_clamps:
            ratio = mu / ga.adhesion if ga.adhesion > 0 else 1.0
            hold += ga.clamp_count * ga.clamp_force * ratio
        if self.pin_holds:
            hold += ga.storm_pin_force
        return hold

    def _friction(self, static: float, kinetic: float, carriage: str) -> float:
        """A brake's friction coefficient: static standing, then down the Stribeck curve."""
        if not self.sliding[carriage]:
            return static
        r = self.speed[carriage] / STRIBECK_SPEED
        return kinetic + (static - kinetic) * math.exp(-r * r)

    def _set_brakes(self, loads: np.ndarray) -> None:
        m = self.model
        m.dof_frictionloss[self.travel_dof["trolley"]] = self.trolley_hold(loads)
        hold = self.gantry_hold()
        # where something holds, the wheels' rolling resistance grows from nothing at rest as
        # the trolley's does, tanh(v / v_eps); else it is the joint's plain dry friction
        rolling = self._gantry_rolling
        if hold > 0.0:
            rolling *= math.tanh(self.speed["gantry"] / self.setup.params[rm.V_EPS])
        m.dof_frictionloss[self.travel_dof["gantry"]] = hold + rolling
        self._gantry_share = hold / (hold + rolling) if hold > 0.0 else 0.0
        self.holding = self.scenario.trolley.brake or hold > 0.0

    def brake_forces(self, state: np.ndarray, control: np.ndarray) -> tuple[float, float]:
        """Brake forces on the trolley (along ``x``) and the gantry (along ``y``) [N], signed.

        The travel joints' friction rows as MuJoCo solves them in ``state`` (a
        ``mjSTATE_FULLPHYSICS`` row) under ``control`` (a ``CONTROL_SPEC`` row) with the
        current chunk's limits; the gantry's less its rolling resistance's share.
        """
        if not self.holding:
            return 0.0, 0.0
        m, data = self.model, self._scratch
        mujoco.mj_setState(m, data, state, STATE_SPEC)
        mujoco.mj_setState(m, data, control, CONTROL_SPEC)
        mujoco.mj_forward(m, data)
        n = data.nefc
        rows = data.efc_type[:n] == _FRICTION_DOF
        ids, force = data.efc_id[:n], data.efc_force[:n]
        f_t, f_g = (float(force[rows & (ids == self.travel_dof[c])].sum()) for c in TRAVEL_JOINTS)
        return f_t, f_g * self._gantry_share

    def wheel_loads(self, sensors: np.ndarray) -> np.ndarray:
        """Vertical wheel loads (FL, FR, RL, RR) [N] in a sensor row."""
        return np.array([max(-sensors[self.sensor[f"load_{w}"]][2], 0.0) for w in WHEELS])

    def _step_tables(self) -> None:
        """The open-loop inputs at every step of the run (index = step number)."""
        p, tr = self.setup.params, self.crane.trolley
        samples = math.floor(self.scenario.duration * self.scenario.output_rate + 1e-9)
        n = samples * self.steps_per_sample + FEEDBACK_STEPS + 1
        t = np.arange(n) * self.dt
        self.step_time = t
        wind = self.interp(self.wind_table, t)
        self._wind = np.column_stack([wind * p[rm.WCOS], wind * p[rm.WSIN]])
        if self.crane.gantry.has_portal:
            ref = self.interp(self.setup.inputs[rm.U_WIND], t)
            self._portal_wind = np.column_stack(
                [ref * p[rm.WCOS] * self.portal_factor[0], ref * p[rm.WSIN] * self.portal_factor[1]]
            )
        ctrl = np.zeros((n, self.model.nu))
        omega = (1.0 + SPEED_BAND) * tr.max_speed / tr.wheel_radius
        ctrl[:, self.drives] = (np.sign(self.interp(self.torque_table, t)) * omega)[:, None]
        speed = (1.0 + SPEED_BAND) * p[rm.V_MAX_G]
        ctrl[:, self.gantry_drive] = np.sign(self.interp(self.gantry_table, t)) * speed
        # the winch's target less the sag it adds (set per chunk with the rope's stiffness)
        ctrl[:, self.winch] = self.interp(self.rope_table, t) - self.scenario.payload.rope_length
        self._ctrl = ctrl

    def controls(self, step: int, nstep: int, feedback: np.ndarray | None) -> np.ndarray:
        """Controls and applied wrenches for ``nstep`` steps from step number ``step``,
        ``(nstep, ncontrol)``.

        ``feedback`` is the sensor row that the bodies' velocities, centres of pressure and
        wheel loads come from, held over the chunk; ``None`` applies no external force.
        """
        m, p, tr = self.model, self.setup.params, self.crane.trolley
        out = np.zeros((nstep, self.ncontrol))
        out[:, : m.nu] = self._ctrl[step : step + nstep]
        out[:, self.winch] -= self.payload.mass * p[rm.GRAV] / self._rope_k
        if feedback is None:
            return out
        wrench = out[:, m.nu :].reshape(nstep, m.nbody, 6)
        wx, wy = self._wind[step : step + nstep].T
        half_rho = p[rm.HALF_RHO]
        s = feedback
        at = self.sensor

        def drag(ca: float, u: np.ndarray) -> np.ndarray:
            return half_rho * ca * u * np.abs(u)

        # trolley: wind at its centre of pressure, rolling resistance at each wheel's contact
        # as the reduced model's -c_rr N tanh(v / v_eps) (a bearing torque would brake a
        # lifted wheel, which then lands skidding)
        com = s[at["frame_com_pos"]]
        v = s[at["trolley_cp_vel"]]
        fx = drag(p[rm.CA_TX], wx - v[0])
        fy = drag(p[rm.CA_TY], wy - v[1])
        arm = s[at["trolley_cp_pos"]] - com
        tx, ty, tz = -arm[2] * fy, arm[2] * fx, arm[0] * fy - arm[1] * fx
        for w in WHEELS:
            load = max(-s[at[f"load_{w}"]][2], 0.0)
            speed = s[at[f"wheel_vel_{w}"]][0]
            roll = -tr.rolling_resistance * load * math.tanh(speed / p[rm.V_EPS])
            arm = s[at[f"wheel_pos_{w}"]] - com
            fx = fx + roll
            ty = ty + (arm[2] - tr.wheel_radius) * roll
            tz = tz - arm[1] * roll
        b = self.body["trolley"]
        wrench[:, b, 0], wrench[:, b, 1] = fx, fy
        wrench[:, b, 3], wrench[:, b, 4], wrench[:, b, 5] = tx, ty, tz
        # payload: along-x and along-y wind at their own centres of pressure
        com = s[at["payload_com_pos"]]
        fx = drag(p[rm.CA_PX], wx - s[at["payload_cp_x_vel"]][0])
        fy = drag(p[rm.CA_PY], wy - s[at["payload_cp_y_vel"]][1])
        ax = s[at["payload_cp_x_pos"]] - com
        ay = s[at["payload_cp_y_pos"]] - com
        b = self.body["payload"]
        wrench[:, b, 0], wrench[:, b, 1] = fx, fy
        wrench[:, b, 3] = -ay[2] * fy
        wrench[:, b, 4] = ax[2] * fx
        wrench[:, b, 5] = ay[0] * fy - ax[1] * fx
        if not self.portal:
            wrench[:, self.body["gantry"], 1] = drag(p[rm.CA_GY], wy - s[at["gantry_vel"]][0])
            return out
        # the structure: wind along x and along y at their centres of pressure on the frame
        # (legs and girder), relative to the structure's motion there
        px, py = self._portal_wind[step : step + nstep].T
        com = s[at["leg_A_com_pos"]]
        fx = drag(self.portal_drag[0], px - s[at["portal_cp_x_vel"]][0])
        fy = drag(self.portal_drag[1], py - s[at["portal_cp_y_vel"]][1])
        ax = s[at["portal_cp_x_pos"]] - com
        ay = s[at["portal_cp_y_pos"]] - com
        b = self.body["frame"]
        wrench[:, b, 0], wrench[:, b, 1] = fx, fy
        wrench[:, b, 3] = -ay[2] * fy
        wrench[:, b, 4] = ax[2] * fx
        wrench[:, b, 5] = ay[0] * fy - ax[1] * fx
        return out
