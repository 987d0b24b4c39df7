"""Cross-check of the reduced-order model against the MuJoCo prototype, full length.

Runs the six cross-check scenarios (:func:`cranesense.prototype.crosscheck.crosscheck_scenarios`)
on both models and prints the agreement table of ``docs/validation.md``: per wheel the RMS
wheel-load difference relative to its nominal load (outside impact transients), the lateral
offset and swing differences, for the prototype as built and for two variants that remove one
piece of physics the reduced model lacks each (the gate's own rotational inertia, the rope's
elasticity). Then the contact-impedance study: heave frequency and landing impact for several
``impedance`` values against the reduced model's spring. Then the carriage scenarios
(:func:`cranesense.prototype.crosscheck.carriage_scenarios`): the trolley's end-buffer impact
(peak force, stroke, impact speed) and the gantry's storm slide (slide onset, brake force
before and after), with the closed forms. Then the whole crane
(:func:`cranesense.prototype.crosscheck.portal_scenarios`): the portal's statics at rest and
with the trolley off-centre, its free sway, and the corner loads of the whole-crane scenarios
against the closed-form statics of the run's own loads and, where the reduced model has the
portal's channels, against the reduced model. Writes one figure per scenario (wheel loads of
both models, same axes) to ``docs/figures/crosscheck-<scenario>.png``, and the portal's
corner loads to ``docs/figures/crosscheck-<portal scenario>.png``.

Run: ``python benchmarks/crosscheck_prototype.py [--figures docs/figures] [--portal-only]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cranesense.physics import model as rm
from cranesense.physics.integrators import RK4
from cranesense.physics.model import CHANNELS, W
from cranesense.physics.simulation import INPUT_STEP, RunResult, build
from cranesense.physics.simulation import simulate_batch as simulate_reduced
from cranesense.prototype import PrototypeOptions, simulate_batch
from cranesense.prototype.crosscheck import (
    Agreement,
    PortalAgreement,
    agreement,
    carriage_scenarios,
    corner_statics,
    crosscheck_scenarios,
    impact,
    nominal_corner_loads,
    portal_agreement,
    portal_scenarios,
    slide_onset,
)
from cranesense.prototype.model import PrototypeModel
from cranesense.prototype.simulation import run_models
from cranesense.spec import WHEELS, load_crane, load_scenario, parse_scenario
from cranesense.spec.crane import CORNERS, PORTAL_FIELDS, CraneSpec

VARIANTS = {
    "prototype": PrototypeOptions(),
    "point gate": PrototypeOptions(point_payload=True),
    "point gate, rigid rope": PrototypeOptions(point_payload=True, rope_rigidity=1e12),
}


def rigid_gantry() -> CraneSpec:
    """The preset with its girder rails on a rigid gantry (no portal model)."""
    return load_crane().with_values(gantry=dict.fromkeys(PORTAL_FIELDS))


def table(rows: list[tuple[str, Agreement]]) -> str:
    head = (
        "| scenario | prototype variant | FL | FR | RL | RR | worst sample | transients "
        "| lateral offset | theta | phi |\n"
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    )
    lines = [head]
    for variant, a in rows:
        wheels = " | ".join(f"{100 * a.wheel_load[w]:.2f}%" for w in WHEELS)
        worst = 100 * max(a.wheel_load_max.values())
        lines.append(
            f"| {a.scenario} | {variant} | {wheels} | {worst:.1f}% | {100 * a.transient:.0f}% "
            f"| {1e3 * a.lateral_offset:.3f} mm | {a.theta:.4f} | {a.phi:.4f} |"
        )
    return "\n".join(lines)


def figure(reduced: RunResult, proto: RunResult, out: Path) -> None:
    fig, axes = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True, constrained_layout=True)
    t = reduced.time
    for ax, w in zip(axes.flat[:4], WHEELS, strict=True):
        name = f"wheel_load_{w}"
        ax.plot(t, reduced[name] / 1e3, color="tab:blue", lw=1.6, label="reduced-order model")
        ax.plot(t, proto[name] / 1e3, color="tab:orange", lw=0.9, label="MuJoCo prototype")
        nominal = reduced.nominal_wheel_load[w] / 1e3
        low, high = ax.get_ylim()
        if low <= nominal <= high:
            ax.axhline(nominal, color="0.6", lw=0.6, ls="--")
        ax.set_ylabel(f"wheel load {w} [kN]")
    axes[0, 0].legend(loc="best", fontsize=8)
    ax = axes[2, 0]
    ax.plot(t, reduced["lateral_offset"] * 1e3, color="tab:blue", lw=1.6)
    ax.plot(t, proto["lateral_offset"] * 1e3, color="tab:orange", lw=0.9)
    ax.set_ylabel("lateral offset [mm]")
    low, high = ax.get_ylim()
    if high - low < 0.1:  # a constant offset shows as constant, not as rounding noise
        middle = 0.5 * (low + high)
        ax.set_ylim(middle - 0.05, middle + 0.05)
    ax = axes[2, 1]
    for angle, style in (("theta", "-"), ("phi", ":")):
        ax.plot(t, np.degrees(reduced[angle]), color="tab:blue", lw=1.6, ls=style)
        ax.plot(t, np.degrees(proto[angle]), color="tab:orange", lw=0.9, ls=style)
    ax.set_ylabel("swing theta (solid), phi (dotted) [deg]")
    for ax in axes[2]:
        ax.set_xlabel("time [s]")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{reduced.scenario.name}: {reduced.scenario.description}", fontsize=10)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _crossings(t: np.ndarray, x: np.ndarray) -> float:
    x = x - x.mean()
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    at = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    return float(1.0 / np.mean(np.diff(at)))


def impedance_study() -> str:
    """Trolley dropped 0.5 mm onto its rails, 20 t gate hanging: heave and landing peak (on a
    rigid gantry: the portal's own heave on its corners would couple in)."""
    crane = rigid_gantry()
    sc = parse_scenario(
        {
            "name": "drop",
            "duration": 0.6,
            "output_rate": 1000.0,
            "payload": {"mass": 20000.0, "rope_length": 12.0},
            "trolley": {"brake": True},
            "gantry": {"brake": True},
        }
    )
    nominal = build(crane, sc).nominal_wheel_load["FL"]
    lines = [
        "| model | impedance d | added mass | heave frequency | landing peak / nominal |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    setup = build(crane, sc)
    y0 = setup.state0.copy()
    y0[W] += 5e-4
    out, _ = RK4(dt=1e-4).integrate(
        y0[None], setup.params[None], setup.inputs[None], INPUT_STEP, sc.duration, 1000.0
    )
    t = out[0, :, 0]
    load = out[0, :, CHANNELS.index("wheel_load_FL")]
    gap = out[0, :, CHANNELS.index("rail_gap_FL")]
    late = t > 0.2
    lines.append(
        f"| reduced (spring) | - | - | {_crossings(t[late], gap[late]):.2f} Hz "
        f"| {load.max() / nominal:.3f} |"
    )
    for d in (0.02, 0.05, 0.1, 0.5, 0.9):
        # a soft rope: the gate hangs on a constant pull, as on the reduced model's rope
        pm = PrototypeModel(crane, sc, PrototypeOptions(impedance=d, rope_rigidity=1e5))
        pm.state0[1 + pm.qadr["trolley_z"]] += 5e-4
        r = run_models([pm])[0]
        late = r.time > 0.2
        lines.append(
            f"| prototype | {d:g} | {pm.added_mass().sum():,.0f} kg "
            f"| {_crossings(r.time[late], r['rail_gap_FL'][late]):.2f} Hz "
            f"| {r['wheel_load_FL'].max() / nominal:.3f} |"
        )
    return "\n".join(lines)


def flange_study() -> str:
    """A 29 deg sideways swing, frictionless rails: the trolley slams into its flanges.

    The ringing after the impact against the lateral-roll modes of the trolley on its flange
    and wheel springs: the rigid body's (mass matrix with the centre of mass 1 m above the
    rails) and the reduced model's equations' (diagonal mass matrix).
    """
    crane = rigid_gantry().with_values(trolley={"lateral_friction": 0.0})
    sc = load_scenario("calm").replace(
        name="flange-impact",
        duration=0.6,
        output_rate=2000.0,
        payload={"phi0": 0.5, "theta0": 0.3},
        trolley={"brake": True},
    )
    tr = crane.trolley
    m, inertia, h = tr.mass, tr.inertia_roll, tr.cm_height
    k_side = crane.wheels.flange_stiffness
    k_roll = 4 * crane.wheels.stiffness * (tr.rail_gauge / 2.0) ** 2
    rigid = np.linalg.eigvals(
        np.linalg.solve([[m, -m * h], [-m * h, inertia + m * h * h]], np.diag([k_side, k_roll]))
    )
    reduced_eqs = np.linalg.eigvals(
        np.linalg.solve(np.diag([m, inertia]), [[k_side, 0.0], [h * k_side, k_roll]])
    )
    lines = [
        "| | lateral-roll modes (flange engaged) | roll ringing after impact | roll peak-to-peak "
        "| FL load range |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    runs = {
        "reduced model": (simulate_reduced([sc], crane)[0], reduced_eqs, "its equations"),
        "prototype": (simulate_batch([sc], crane)[0], rigid, "rigid body"),
    }
    for label, (r, modes, source) in runs.items():
        window = (r.time > 0.12) & (r.time < 0.45)
        roll = r["roll"][window] - r["roll"][window].mean()
        f = np.fft.rfftfreq(roll.size, r.time[1] - r.time[0])
        peak = f[1:][np.argmax(np.abs(np.fft.rfft(roll * np.hanning(roll.size)))[1:])]
        hz = np.sort(np.sqrt(np.real(modes))) / (2 * np.pi)
        load = r["wheel_load_FL"][window] / 1e3
        lines.append(
            f"| {label} | {hz[0]:.1f} / {hz[1]:.1f} Hz ({source}) "
            f"| {peak:.1f} Hz | {np.ptp(r['roll'][window]):.2e} rad "
            f"| {load.min():.0f}-{load.max():.0f} kN |"
        )
    return "\n".join(lines)


def _diff(a: float, b: float, digits: int = 1) -> str:
    return f"{100 * (b - a) / a:+.{digits}f}%"


def carriage_study() -> str:
    """Buffer impact and storm slide on both models, with the closed forms."""
    crane = load_crane()
    scenarios = carriage_scenarios()
    reduced = simulate_reduced(scenarios, crane)
    proto = simulate_batch(scenarios, crane)
    runs = {sc.name: (r, p) for sc, r, p in zip(scenarios, reduced, proto, strict=True)}
    lines = [
        "| scenario | measure | reduced | prototype | difference | closed form |",
        "| --- | --- | ---: | ---: | ---: | ---: |",
    ]
    r, p = runs["buffer-impact"]
    a, b = impact(r), impact(p)
    k, m = crane.trolley.buffer.stiffness, crane.trolley.mass
    lines += [
        f"| buffer-impact | impact speed | {a.speed:.3f} m/s | {b.speed:.3f} m/s "
        f"| {_diff(a.speed, b.speed)} | - |",
        f"| buffer-impact | contact time | {a.time:.2f} s | {b.time:.2f} s "
        f"| {b.time - a.time:+.2f} s | - |",
        f"| buffer-impact | buffer force peak | {a.force / 1e3:.1f} kN | {b.force / 1e3:.1f} kN "
        f"| {_diff(a.force, b.force)} | {a.speed * np.sqrt(k * m) / 1e3:.1f} kN (spring) |",
        f"| buffer-impact | stroke | {1e3 * a.stroke:.1f} mm | {1e3 * b.stroke:.1f} mm "
        f"| {_diff(a.stroke, b.stroke)} | {1e3 * a.speed * np.sqrt(m / k):.1f} mm (spring) |",
    ]
    for w in ("FL", "RL"):
        name = f"wheel_load_{w}"
        lines.append(
            f"| buffer-impact | {w} load range "
            f"| {r[name].min() / 1e3:.1f}-{r[name].max() / 1e3:.1f} kN "
            f"| {p[name].min() / 1e3:.1f}-{p[name].max() / 1e3:.1f} kN | - | - |"
        )
    r, p = runs["storm-slide"]
    sc = next(s for s in scenarios if s.name == "storm-slide")
    ga, tr = crane.gantry, crane.trolley
    weight = (tr.mass + ga.mass + sc.payload.mass + crane.hoist.lifting_beam_mass) * 9.80665
    hold = ga.adhesion * sc.track.adhesion_factor * ga.brakes * weight
    params = build(crane, sc).params
    ca = params[rm.CA_GY] + params[rm.CA_TY] + params[rm.CA_PY]
    v_slide = np.sqrt(hold / (params[rm.HALF_RHO] * ca))
    ta, tb = slide_onset(r), slide_onset(p)
    wind = [float(np.interp(t, x.time, x["wind_speed"])) for x, t in ((r, ta), (p, tb))]
    peak = [float(np.abs(x["brake_force_gantry"]).max()) for x in (r, p)]
    late = [float(abs(x["brake_force_gantry"][-1])) for x in (r, p)]
    lines += [
        f"| storm-slide | slide onset (0.01 m/s) | {ta:.2f} s ({wind[0]:.1f} m/s) "
        f"| {tb:.2f} s ({wind[1]:.1f} m/s) | {tb - ta:+.2f} s "
        f"| {v_slide:.1f} m/s (let go) |",
        f"| storm-slide | brake force, held | {peak[0] / 1e3:.1f} kN | {peak[1] / 1e3:.1f} kN "
        f"| {_diff(peak[0], peak[1])} | {hold / 1e3:.1f} kN |",
        f"| storm-slide | brake force, sliding | {late[0] / 1e3:.1f} kN | {late[1] / 1e3:.1f} kN "
        f"| {_diff(late[0], late[1])} | {hold * ga.kinetic_friction / ga.adhesion / 1e3:.1f} kN |",
        f"| storm-slide | gantry travel at the end | {r['gantry_y'][-1]:.3f} m "
        f"| {p['gantry_y'][-1]:.3f} m | {_diff(r['gantry_y'][-1], p['gantry_y'][-1])} | - |",
    ]
    return "\n".join(lines)


def portal_table(rows: list[tuple[str, PortalAgreement]]) -> str:
    head = (
        "| scenario | compared with | A1 | A2 | B1 | B2 | worst sample | largest change |\n"
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
    )
    lines = [head]
    for against, a in rows:
        corners = " | ".join(f"{100 * a.corner_load[c]:.2f}%" for c in CORNERS)
        worst = 100 * max(a.corner_load_max.values())
        change = 100 * max(a.change.values())
        lines.append(f"| {a.scenario} | {against} | {corners} | {worst:.1f}% | {change:.1f}% |")
    return "\n".join(lines)


def portal_statics() -> str:
    """At rest: corner-load sum against the weight; trolley with the gate at 5 m: the shift
    between the rails against ``P e / span``; free sway against the spec's frequencies."""
    crane = load_crane()
    g = crane.environment.gravity
    base = {
        "name": "rest",
        "duration": 2.0,
        "output_rate": 200.0,
        "payload": {"mass": 20000.0, "rope_length": 12.0},
        "trolley": {"brake": True},
        "gantry": {"brake": True},
    }
    lines = ["| measure | prototype | closed form | difference |", "| --- | ---: | ---: | ---: |"]
    rest, off = simulate_batch(
        [
            parse_scenario(base),
            parse_scenario({**base, "trolley": {"brake": True, "position0": 5.0}}),
        ],
        crane,
    )
    weight = (crane.gantry.mass + crane.trolley.mass + 21500.0) * g
    total = sum(rest[f"gantry_load_{c}"] for c in CORNERS)
    worst = total[np.argmax(np.abs(total - weight))]
    lines.append(
        f"| corner loads' sum at rest | {total.mean() / 1e3:.3f} kN | {weight / 1e3:.3f} kN "
        f"| {_diff(weight, total.mean(), 4)} (worst sample {_diff(weight, worst, 4)}) |"
    )
    loads = np.column_stack([off[f"gantry_load_{c}"] for c in CORNERS])[-50:].mean(axis=0)
    shift = (loads[2] + loads[3] - loads[0] - loads[1]) / 2.0
    p_e = (crane.trolley.mass + 21500.0) * g * 5.0 / crane.gantry.span
    lines.append(
        f"| rail B - rail A over 2, trolley and gate at e = 5 m | {shift / 1e3:.2f} kN "
        f"| {p_e / 1e3:.2f} kN (P e / span) | {_diff(p_e, shift)} |"
    )
    still = crane.with_values(
        aerodynamics={"air_density": 1e-9},
        trolley={"adhesion": 10.0, "sliding_friction": 10.0},
        gantry={"adhesion": 10.0, "sliding_friction": 10.0},
    )
    sc = parse_scenario({**base, "duration": 6.0, "payload": {"mass": 0.0, "rope_length": 12.0}})
    for axis in ("x", "y"):
        pm = PrototypeModel(still, sc)
        pm.state0[1 + pm.qadr[f"gantry_sway_{axis}"]] += 3e-4
        r = run_models([pm])[0]
        sway = r[f"gantry_sway_{axis}"]
        f = _crossings(r.time, sway)
        spec = getattr(crane.gantry, f"sway_frequency_{axis}")
        peaks = [i for i in range(1, sway.size - 1) if sway[i - 1] < sway[i] >= sway[i + 1]]
        zeta = np.log(sway[peaks[0]] / sway[peaks[-1]]) / (2 * np.pi * (len(peaks) - 1))
        spec_zeta = getattr(crane.gantry, f"sway_damping_{axis}")
        lines.append(
            f"| free sway frequency, {axis} | {f:.4f} Hz | {spec:.4f} Hz (spec) "
            f"| {_diff(spec, f)} |"
        )
        lines.append(
            f"| free sway damping, {axis} | {100 * zeta:.2f}% | {100 * spec_zeta:.2f}% (spec) "
            f"| {_diff(spec_zeta, zeta)} |"
        )
    return "\n".join(lines)


def portal_figure(
    proto: RunResult, statics: np.ndarray, reduced: RunResult | None, out: Path
) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True, constrained_layout=True)
    t = proto.time
    nominal = nominal_corner_loads(proto.crane, proto.scenario)
    for i, (ax, c) in enumerate(zip(axes.flat, CORNERS, strict=True)):
        if reduced is not None:
            ax.plot(
                t,
                reduced[f"gantry_load_{c}"] / 1e3,
                color="tab:blue",
                lw=1.6,
                label="reduced-order model",
            )
        ax.plot(
            t, proto[f"gantry_load_{c}"] / 1e3, color="tab:orange", lw=0.9, label="MuJoCo prototype"
        )
        ax.plot(t, statics[:, i] / 1e3, color="0.2", lw=0.7, ls=":", label="closed-form statics")
        ax.axhline(nominal[c] / 1e3, color="0.6", lw=0.6, ls="--")
        ax.set_ylabel(f"corner load {c} [kN]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{proto.scenario.name}: {proto.scenario.description}", fontsize=9)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def portal_study(figures: Path) -> str:
    """The whole-crane scenarios, full length: corner loads against the statics and the
    reduced model (where it has the portal's channels)."""
    crane = load_crane()
    scenarios = portal_scenarios()
    proto = simulate_batch(scenarios, crane, threads=2)
    has_portal = "gantry_load_A1" in CHANNELS
    reduced = simulate_reduced(scenarios, crane) if has_portal else [None] * len(scenarios)
    rows: list[tuple[str, PortalAgreement]] = []
    figures.mkdir(parents=True, exist_ok=True)
    for p, r in zip(proto, reduced, strict=True):
        statics = corner_statics(p)
        if r is not None:
            rows.append(("reduced model", portal_agreement(r, p)))
        rows.append(("statics with the sway's inertia", portal_agreement(p, statics)))
        rows.append(("quasi-statics", portal_agreement(p, corner_statics(p, sway_inertia=False))))
        path = figures / f"crosscheck-{p.scenario.name}.png"
        portal_figure(p, statics, r, path)
        print(f"wrote {path}")
    note = "" if has_portal else "\n\n(the reduced model has no portal channels: not compared)"
    return portal_table(rows) + note


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", type=Path, default=Path("docs/figures"))
    ap.add_argument(
        "--portal-only", action="store_true", help="only the whole crane's statics and scenarios"
    )
    args = ap.parse_args()
    if args.portal_only:
        _portal(args.figures)
        return
    crane = load_crane()
    scenarios = crosscheck_scenarios()
    reduced = simulate_reduced(scenarios, crane)
    rows: list[tuple[str, Agreement]] = []
    runs = {}
    for variant, options in VARIANTS.items():
        proto = simulate_batch(scenarios, crane, threads=2, options=options)
        runs[variant] = proto
        rows += [(variant, agreement(r, p)) for r, p in zip(reduced, proto, strict=True)]
    rows.sort(key=lambda row: [s.name for s in scenarios].index(row[1].scenario))
    print("RMS wheel-load difference relative to nominal, outside impact transients;")
    print("worst sample: largest single difference, every sample included.\n")
    print(table(rows))
    print("\nContact impedance: trolley dropped 0.5 mm onto its rails with the 20 t gate,")
    print("rigid gantry.\n")
    print(impedance_study())
    print("\nFlange impact: 29 deg sideways swing on frictionless rails, rigid gantry.\n")
    print(flange_study())
    print("\nCarriages: end-buffer impact and storm slide.\n")
    print(carriage_study())
    args.figures.mkdir(parents=True, exist_ok=True)
    for r, p in zip(reduced, runs["prototype"], strict=True):
        path = args.figures / f"crosscheck-{r.scenario.name}.png"
        figure(r, p, path)
        print(f"wrote {path}")
    _portal(args.figures)


def _portal(figures: Path) -> None:
    print("\nThe portal: statics at rest, trolley off-centre, free sway.\n")
    print(portal_statics())
    print("\nWhole crane: RMS corner-load difference relative to each corner's nominal load;")
    print("largest change: the largest corner-load change from nominal in the scenario.\n")
    print(portal_study(figures))


if __name__ == "__main__":
    main()
