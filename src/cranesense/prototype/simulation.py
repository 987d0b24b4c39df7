"""Running the prototype: batches of scenarios stepped with ``mujoco.rollout`` on threads.

A run advances :data:`FEEDBACK_STEPS` steps (a *chunk*, 20 ms) per rollout call. Within a chunk
the controls are open loop: the winch's rope length and the wind speed step by step from the
input table, the drives' torque at the chunk's middle. What depends on the motion is fed back at
chunk boundaries and held over the chunk: each body's velocity and centre of pressure for its
wind force (the wind relative to the body; a body's speed changes by millimetres per second in
20 ms), the wheel loads for the adhesion, friction and brake limits, the carriages' speeds for
whether a brake holds with its static or kinetic friction and whether the storm pin has sheared.
The drives' speed hold, a stiff loop, is fed back every step inside MuJoCo by the velocity
servos; the brakes' friction and the end buffers are constraints, solved every step.

Sample ``k`` is the state before step ``k * steps_per_sample`` and the sensors MuJoCo computes in
that step: the reduced model's time grid. Threads only share the work: a run's result does not
depend on the batch it is in or the thread count. SI units.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import mujoco
import mujoco.rollout
import numpy as np

from cranesense.physics import model as rm
from cranesense.physics.model import CHANNELS
from cranesense.physics.simulation import RunResult, SimulationError
from cranesense.prototype.model import CONTROL_SPEC, FEEDBACK_STEPS, PrototypeModel
from cranesense.prototype.options import PrototypeOptions
from cranesense.prototype.portal import PORTAL_CHANNELS, stability_margin
from cranesense.spec import WHEELS, CraneSpec, Scenario, load_crane
from cranesense.spec.crane import CORNERS

SOLVER = "mujoco-implicitfast"
"""``RunResult.solver`` of prototype runs (MuJoCo's step; the step size is in ``extra``)."""

Progress = Callable[[float], None]


def simulate(
    scenario: Scenario,
    crane: CraneSpec | None = None,
    progress: Progress | None = None,
    *,
    options: PrototypeOptions | None = None,
) -> RunResult:
    """Run one scenario on the prototype (see :func:`simulate_batch`).

    The crane defaults to the scenario's ``crane`` preset, else ``hydropower-150t``.
    """
    crane = crane if crane is not None else load_crane(scenario.crane)
    return simulate_batch([scenario], crane, progress=progress, options=options)[0]


def simulate_batch(
    scenarios: list[Scenario],
    crane: CraneSpec | None = None,
    threads: int = 1,
    progress: Progress | None = None,
    *,
    options: PrototypeOptions | None = None,
    raise_on_failure: bool = True,
) -> list[RunResult]:
    """Run many scenarios on one crane with ``mujoco.rollout``.

    Parameters
    ----------
    scenarios
        What to run; scenarios of different output rates run in separate groups.
    crane
        The crane; default ``hydropower-150t``.
    threads
        Rollout threads (1: on the calling thread).
    progress
        Called with the fraction done, restarting for each group.
    options
        Prototype settings; default :class:`PrototypeOptions`.
    raise_on_failure
        A diverged run raises :class:`~cranesense.physics.simulation.SimulationError`;
        if false its channels hold NaN from the failure on.

    Returns
    -------
    list[RunResult]
        In the order of ``scenarios``, ``model == "prototype"``, with the reduced model's
        channels (:data:`cranesense.physics.model.CHANNELS`) on its time grid and its nominal
        wheel loads.
    """
    crane = crane if crane is not None else load_crane()
    models = [PrototypeModel(crane, sc, options) for sc in scenarios]
    return run_models(models, threads, progress, raise_on_failure)


def run_models(
    models: Sequence[PrototypeModel],
    threads: int = 1,
    progress: Progress | None = None,
    raise_on_failure: bool = True,
) -> list[RunResult]:
    """Run prepared models (whose initial ``state0`` a caller may have changed)."""
    if threads < 1:
        raise ValueError(f"threads must be >= 1, got {threads}")
    results: list[RunResult | None] = [None] * len(models)
    groups: dict[tuple[float, float], list[int]] = {}
    for i, pm in enumerate(models):
        groups.setdefault((pm.scenario.output_rate, pm.dt), []).append(i)
    with mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        for idx in groups.values():
            group = [models[i] for i in idx]
            for i, pm, (channels, failed_at) in zip(
                idx, group, _run_group(pool, group, threads, progress), strict=True
            ):
                if failed_at is not None and raise_on_failure:
                    raise SimulationError(
                        f"scenario {pm.scenario.name!r} diverged at t = {failed_at:.3f} s "
                        "on the prototype (MuJoCo reset or non-finite state)"
                    )
                results[i] = RunResult(
                    channels=channels,
                    crane=pm.crane,
                    scenario=pm.scenario,
                    nominal_wheel_load=dict(pm.setup.nominal_wheel_load),
                    solver=SOLVER,
                    model="prototype",
                    extra={
                        "mujoco": mujoco.__version__,
                        "timestep": f"{pm.dt:.6g}",
                        "impedance": f"{pm.options.impedance:g}",
                    },
                )
    return [r for r in results if r is not None]


def _run_group(
    pool: mujoco.rollout.Rollout,
    models: Sequence[PrototypeModel],
    threads: int,
    progress: Progress | None,
) -> list[tuple[dict[str, np.ndarray], float | None]]:
    """Step models of one output rate and step size together; their channels and failure
    times (``None``: ran through)."""
    first = models[0]
    every, dt = first.steps_per_sample, first.dt
    rate = first.scenario.output_rate
    nq, nv, ns = first.model.nq, first.model.nv, first.model.nsensordata
    counts = [math.floor(pm.scenario.duration * rate + 1e-9) for pm in models]
    n_max = max(counts)
    nb = len(models)
    qpos = np.full((nb, n_max + 1, nq), np.nan)
    qvel = np.full((nb, n_max + 1, nv), np.nan)
    sens = np.full((nb, n_max + 1, ns), np.nan)
    holds = np.full((nb, n_max + 1, 3), np.nan)  # brake forces (trolley, gantry), pin
    failed: list[float | None] = [None] * nb
    for pm in models:
        pm.reset_holds()
    state = np.stack([pm.state0 for pm in models])
    feedback = np.stack([pm.data_at(pm.state0).sensordata.copy() for pm in models])
    warmstart = np.zeros((nb, nv))
    datas = [mujoco.MjData(first.model) for _ in range(threads)]
    # chunks of FEEDBACK_STEPS steps; sample k is the state before step k * every and the
    # sensors of that step, wherever in a chunk it falls
    length = FEEDBACK_STEPS
    last_step = [n * every for n in counts]
    active = list(range(nb))
    for c in range(max(last_step) // length + 1):
        first_step = c * length
        active = [b for b in active if failed[b] is None and first_step <= last_step[b]]
        if not active:
            break
        t0 = first_step * dt
        control = np.empty((len(active), length, first.ncontrol))
        for j, b in enumerate(active):
            pm = models[b]
            at = pm.sensor
            pm.update_holds(feedback[b][at["trolley_vel"]][0], feedback[b][at["gantry_vel"]][0])
            pm.set_chunk(t0 + 0.5 * (length - 1) * dt, pm.wheel_loads(feedback[b]))
            control[j] = pm.controls(first_step, length, feedback[b])
        out_state = np.empty((len(active), length, first.nstate))
        out_sens = np.empty((len(active), length, ns))
        pool.rollout(
            [models[b].model for b in active],
            datas,
            np.ascontiguousarray(state[active]),
            control,
            control_spec=CONTROL_SPEC,
            skip_checks=True,
            nstep=length,
            initial_warmstart=np.ascontiguousarray(warmstart[active]),
            state=out_state,
            sensordata=out_sens,
        )
        steps = np.arange(first_step, first_step + length)
        picks = np.flatnonzero(steps % every == 0)
        for j, b in enumerate(active):
            for i in picks:
                k = steps[i] // every
                if k > counts[b]:
                    break
                before = state[b] if i == 0 else out_state[j, i - 1]
                qpos[b, k] = before[1 : 1 + nq]
                qvel[b, k] = before[1 + nq : 1 + nq + nv]
                sens[b, k] = out_sens[j, i]
                holds[b, k, :2] = models[b].brake_forces(before, control[j, i])
                holds[b, k, 2] = float(models[b].pin_holds)
            last = out_state[j, -1]
            # MuJoCo resets a simulation whose accelerations blow up: time jumps back
            if not np.all(np.isfinite(last)) or abs(last[0] - t0 - length * dt) > 0.5 * dt:
                failed[b] = t0
                k = -(-first_step // every)  # the first sample of this chunk
                qpos[b, k:] = qvel[b, k:] = sens[b, k:] = holds[b, k:] = np.nan
                continue
            state[b] = last
            feedback[b] = out_sens[j, -1]
            if length > 1:  # the last step's acceleration warm-starts the next chunk
                velocity = out_state[j, -2:, 1 + nq : 1 + nq + nv]
                warmstart[b] = (velocity[1] - velocity[0]) / dt
        if progress is not None:
            progress(min(1.0, (first_step + length) / (max(last_step) + 1)))
    out = []
    for b, pm in enumerate(models):
        n = counts[b] + 1
        times = np.arange(n) / rate
        row = (qpos[b, :n], qvel[b, :n], sens[b, :n], holds[b, :n])
        out.append((channels(pm, times, *row), failed[b]))
    return out


def channels(
    pm: PrototypeModel,
    times: np.ndarray,
    qpos: np.ndarray,
    qvel: np.ndarray,
    sens: np.ndarray,
    holds: np.ndarray,
) -> dict[str, np.ndarray]:
    """The reduced model's output channels (:data:`CHANNELS`) from the prototype's samples.

    Measured on the prototype: the wheel loads (vertical contact force), rail gaps, pose,
    lateral offset (the centre of mass's, relative to the girder rails), swing angles, rates
    and rope length (from the drum-to-payload vector, in the world), rope tension (the winch),
    trolley acceleration. By the reduced model's definitions: ``vertical_lift`` (the centre of
    mass above its seated height under the current vertical loads, with the prototype's rope
    pull), ``trolley_torque`` and ``gantry_torque`` (the inverter rule at the carriage's
    measured speed, before adhesion; the prototype's servos apply it within adhesion),
    ``hoist_speed`` (the winch's commanded speed), ``hoist_torque`` (tension times the drum
    arm) and ``wind_speed`` (the input gust). The prototype's own carriage channels: buffer
    force (the buffer's and the end stop's tendon-limit forces) and stroke (how far the point
    at the buffer's height is past the travel range), brake forces (the travel joints' friction
    rows, ``holds[:, :2]``) and the storm pin (``holds[:, 2]``).
    """
    p, tr, s = pm.setup.params, pm.crane.trolley, pm.sensor
    q, v = pm.qadr, pm.vadr
    out: dict[str, np.ndarray] = {"time": times}
    out["trolley_x"] = qpos[:, q["trolley_x"]]
    out["trolley_speed"] = qvel[:, v["trolley_x"]]
    out["gantry_y"] = qpos[:, q["gantry_y"]]
    out["gantry_speed"] = qvel[:, v["gantry_y"]]
    rel = sens[:, s["payload_com_pos"]] - sens[:, s["drum_pos"]]
    rel_v = sens[:, s["payload_com_vel"]] - sens[:, s["drum_vel"]]
    length = np.linalg.norm(rel, axis=1)
    out["theta"] = np.arctan2(rel[:, 0], -rel[:, 2])
    out["phi"] = np.arcsin(np.clip(rel[:, 1] / length, -1.0, 1.0))
    out["theta_rate"] = (rel[:, 0] * rel_v[:, 2] - rel[:, 2] * rel_v[:, 0]) / (
        rel[:, 0] ** 2 + rel[:, 2] ** 2
    )
    length_rate = np.einsum("ij,ij->i", rel, rel_v) / length
    out["phi_rate"] = (rel_v[:, 1] - rel[:, 1] * length_rate / length) / (
        length * np.cos(out["phi"])
    )
    out["rope_length"] = length
    tension = -sens[:, s["winch_force"]][:, 0]
    out["rope_tension"] = tension
    for w in WHEELS:
        out[f"wheel_load_{w}"] = np.maximum(-sens[:, s[f"load_{w}"]][:, 2], 0.0)
    com = sens[:, s["trolley_com_pos"]]
    # the centre of mass is measured on the girder rails (the gantry's frame without a portal)
    out["lateral_offset"] = com[:, 1] - tr.cm_offset_y
    # seated reference: the body on all four wheels under the current vertical loads
    pull = tension * rel[:, 2] / length  # the rope's vertical pull on the trolley (negative)
    k, settle = p[rm.K_W], p[rm.SETTLE0 : rm.SETTLE0 + 4]
    wx, wy = p[rm.WX0 : rm.WX0 + 4], p[rm.WY0 : rm.WY0 + 4]
    q0 = -p[rm.M_T] * p[rm.GRAV] + pull - k * settle.sum()
    q1 = p[rm.XS_REL] * pull - k * (wx @ settle)
    q2 = p[rm.YS_REL] * pull - k * (wy @ settle)
    kinv = p[rm.KINV0 : rm.KINV0 + 3]
    seat = kinv[0] * q0 + kinv[1] * q1 + kinv[2] * q2
    out["vertical_lift"] = com[:, 2] - tr.cm_height - seat
    out["wind_speed"] = pm.interp(pm.wind_table, times)
    command = pm.interp(pm.setup.inputs[rm.U_TROLLEY_TORQUE], times)
    out["trolley_torque"] = _drive_torque(command, out["trolley_speed"], tr.max_speed)
    command = pm.interp(pm.setup.inputs[rm.U_GANTRY_TORQUE], times)
    out["gantry_torque"] = _drive_torque(command, out["gantry_speed"], p[rm.V_MAX_G])
    out["hoist_speed"] = pm.interp(pm.hoist_table, times)
    out["hoist_torque"] = tension * p[rm.TORQUE_ARM]
    for i, w in enumerate(WHEELS):
        out[f"rail_gap_{w}"] = sens[:, s[f"wheel_on_rails_{w}"]][:, 2] - tr.wheel_radius + settle[i]
    out["pitch"] = qpos[:, q["trolley_pitch"]]
    out["roll"] = qpos[:, q["trolley_roll"]]
    out["trolley_accel"] = sens[:, s["trolley_origin_acc"]][:, 0]
    for carriage in ("trolley", "gantry"):
        force = (
            sens[:, s[f"{carriage}_buffer_force"]][:, 0]
            + sens[:, s[f"{carriage}_stop_force"]][:, 0]
        )
        out[f"buffer_force_{carriage}"] = force
        travel = getattr(pm.crane, carriage).travel_range
        pos = sens[:, s[f"{carriage}_buffer_pos"]][:, 0]
        if travel is None:
            out[f"buffer_stroke_{carriage}"] = np.zeros_like(pos)
        else:
            out[f"buffer_stroke_{carriage}"] = np.maximum(
                0.0, np.maximum(pos - travel[1], travel[0] - pos)
            )
    out["brake_force_trolley"] = holds[:, 0]
    out["brake_force_gantry"] = holds[:, 1]
    out["storm_pin"] = holds[:, 2]
    out.update(portal_channels(pm, sens, qpos))
    names = dict.fromkeys((*CHANNELS, *PORTAL_CHANNELS))
    return {name: np.asarray(out[name], dtype=float) for name in names}


def portal_channels(
    pm: PrototypeModel, sens: np.ndarray, qpos: np.ndarray
) -> dict[str, np.ndarray]:
    """The portal's channels (:data:`~cranesense.prototype.portal.PORTAL_CHANNELS`); NaN on a
    crane without a portal.

    Corner loads are the bogies' vertical contact forces, a corner's lift the height of its
    bogie's lowest point above the rail (0 while it presses), the tilts the base's joints, the
    sway the girder's rail-top centre in the base's frame, and the stability margin
    :func:`~cranesense.prototype.portal.stability_margin` with the whole crane's weight at its
    centre of mass (trolley and hoisted load where they are) and the measured corner loads.
    """
    n = sens.shape[0]
    if not pm.portal:
        return {name: np.full(n, np.nan) for name in PORTAL_CHANNELS}
    s, q, ga = pm.sensor, pm.qadr, pm.crane.gantry
    out: dict[str, np.ndarray] = {}
    loads = np.column_stack(
        [np.maximum(-sens[:, s[f"corner_load_{c}"]][:, 2], 0.0) for c in CORNERS]
    )
    radius = ga.wheel_radius
    for i, c in enumerate(CORNERS):
        out[f"gantry_load_{c}"] = loads[:, i]
        out[f"gantry_lift_{c}"] = np.maximum(sens[:, s[f"bogie_pos_{c}"]][:, 2] - radius, 0.0)
    for axis in ("x", "y"):
        out[f"gantry_tilt_{axis}"] = qpos[:, q[f"gantry_tilt_{axis}"]]
    sway = sens[:, s["girder_sway"]]
    out["gantry_sway_x"] = sway[:, 0]
    out["gantry_sway_y"] = sway[:, 1]
    com = sens[:, s["crane_com"]]
    weight = float(pm.model.body_subtreemass[pm.body["gantry"]]) * pm.setup.params[rm.GRAV]
    gantry_y = qpos[:, q["gantry_y"]]
    margin = np.full(n, np.nan)
    for k in range(n):
        if np.all(np.isfinite(loads[k])) and np.isfinite(com[k, 0]):
            margin[k] = stability_margin(
                loads[k], ga.span, ga.base, weight, com[k, 0], com[k, 1] - gantry_y[k]
            )
    out["stability_margin"] = margin
    return out


def _drive_torque(command: np.ndarray, speed: np.ndarray, max_speed: float) -> np.ndarray:
    # the reduced model's own rule, sample by sample (NaN once a run has failed)
    pairs = zip(command.tolist(), speed.tolist(), strict=True)
    return np.array([rm.drive_torque(c, v, float(max_speed)) for c, v in pairs])
