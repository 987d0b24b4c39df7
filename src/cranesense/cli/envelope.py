"""``cranesense envelope``: the trolley's safe operating envelope over wind and torque."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from cranesense.cli._common import console, fail, user_errors
from cranesense.cli.envelope_whole import parse_criteria, whole_crane_envelope
from cranesense.doe.envelope import liftoff_wind_speed, operating_envelope, wind_sweep
from cranesense.physics.simulation import nominal_wheel_loads_for
from cranesense.report.envelope_figure import envelope_figure, save_figure
from cranesense.safety import storm
from cranesense.safety.wind_envelope import CRITERIA
from cranesense.spec import WHEELS, CraneSpec, load_crane

SWEEP_TOP = 150.0
"""Highest mean wind speed searched for lift-off [m/s]."""


def parse_range(text: str, option: str) -> np.ndarray:
    """``START:STOP:N`` -> N evenly spaced values (``N >= 2``), or a single number."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            return np.array([float(parts[0])])
        if len(parts) == 3:
            start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n >= 2 and math.isfinite(start) and math.isfinite(stop) and stop > start:
                return np.linspace(start, stop, n)
    except ValueError:
        pass
    fail(f"{option} = {text!r}: expected START:STOP:N with STOP > START and N >= 2")


def parse_mass(text: str, option: str = "--loads") -> float:
    """A hoisted mass [kg] from ``20t``, ``20000kg`` or ``0``.

    A number other than 0 needs its unit: ``20`` could mean 20 t as well as 20 kg.
    """
    raw = text.strip().lower()
    try:
        if raw.endswith("kg"):
            value = float(raw[:-2])
        elif raw.endswith("t"):
            value = float(raw[:-1]) * 1000.0
        else:
            value = float(raw)
            if value != 0.0:
                fail(f"{option} = {text!r}: give the unit, {raw}t or {raw}kg")
    except ValueError:
        fail(f"{option} = {text!r}: expected a mass like 20t or 20000kg")
    if not (math.isfinite(value) and value >= 0):
        fail(f"{option} = {text!r}: a mass must be zero or positive")
    return value


def trolley_sliding_wind(spec: CraneSpec, hoisted_gate: float, direction: float) -> float:
    """Wind speed at which the wind along the girder overcomes what the trolley's drive can
    brake, with ``hoisted_gate`` [kg] on the beam (``inf`` for a wind across the girder)."""
    hoisted = hoisted_gate + spec.hoist.lifting_beam_mass
    loads = nominal_wheel_loads_for(spec, hoisted)
    hold = storm.trolley_hold(spec, [loads[w] for w in WHEELS], braked=False)
    per_unit = abs(storm.wind_force_along(spec, "trolley", 1.0, direction, hoisted))
    return math.sqrt(hold / per_unit) if per_unit > 1e-9 else math.inf


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def envelope(
    crane: Annotated[str | None, typer.Option("--crane", metavar="NAME|FILE")] = None,
    winds: Annotated[
        str, typer.Option("--winds", metavar="START:STOP:N", help="Mean wind speeds [m/s].")
    ] = "0:40:11",
    torques: Annotated[
        str, typer.Option("--torques", metavar="START:STOP:N", help="Wheel torques [N*m].")
    ] = "0:13000:7",
    loads: Annotated[
        str, typer.Option("--loads", help="Hoisted gate masses, comma separated (t or kg).")
    ] = "0t,20t",
    direction: Annotated[
        float, typer.Option("--direction", help="Wind direction [deg from +x].")
    ] = 0.0,
    out: Annotated[Path, typer.Option("--out", metavar="PNG")] = Path("envelope.png"),
    liftoff: Annotated[
        bool,
        typer.Option(
            "--liftoff/--no-liftoff",
            help="Search the lift-off wind speed and sweep the wind up to 150 m/s.",
        ),
    ] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print the grid as JSON.")] = False,
    whole_crane: Annotated[
        bool,
        typer.Option(
            "--whole-crane",
            help="The whole crane's safe region over wind speed and direction instead, with "
            "the criterion that binds (options below; --winds, --torques, --loads, "
            "--direction and --liftoff are the trolley envelope's).",
        ),
    ] = False,
    load: Annotated[
        str, typer.Option("--load", help="--whole-crane: hoisted gate mass (t or kg).")
    ] = "20t",
    trolley_at: Annotated[
        float, typer.Option("--trolley-at", help="--whole-crane: trolley from mid-span [m].")
    ] = 0.0,
    torque: Annotated[
        float | None,
        typer.Option(
            "--torque",
            help="--whole-crane: trolley wheel torque of the simulated runs [N*m] "
            "(default the crane's advisory trolley_torque_max).",
        ),
    ] = None,
    directions: Annotated[
        int,
        typer.Option("--directions", help="--whole-crane: wind directions over the circle."),
    ] = 24,
    max_wind: Annotated[
        float,
        typer.Option(
            "--max-wind",
            help="--whole-crane: highest wind of the simulated search and of the plot [m/s].",
        ),
    ] = 80.0,
    criteria: Annotated[
        str,
        typer.Option(
            "--criteria",
            help="--whole-crane: comma list of trolley_wheel, trolley_slide, gantry_corner, "
            "gantry_slide, overturning.",
        ),
    ] = ",".join(CRITERIA),
    clamps: Annotated[
        bool, typer.Option("--clamps", help="--whole-crane: the gantry's rail clamps set.")
    ] = False,
    csv_out: Annotated[
        Path | None,
        typer.Option("--csv", metavar="CSV", help="--whole-crane: write the boundary as CSV."),
    ] = None,
) -> None:
    """Minimum wheel-load ratio over mean wind speed x trolley torque, per hoisted load; with
    --whole-crane, the safe region over wind speed and direction for the whole crane."""
    if whole_crane:
        gate = parse_mass(load, "--load")
        if not math.isfinite(trolley_at):
            fail(f"--trolley-at = {trolley_at!r}: expected metres from mid-span")
        if torque is not None and not (math.isfinite(torque) and torque >= 0.0):
            fail(f"--torque = {torque!r}: a wheel torque must be zero or positive")
        if not 1 <= directions <= 360:
            fail(f"--directions = {directions}: expected 1 to 360 directions")
        if not (math.isfinite(max_wind) and max_wind > 0.0):
            fail(f"--max-wind = {max_wind!r}: a wind speed must be positive")
        whole_crane_envelope(
            crane, gate, trolley_at, torque, directions, max_wind, parse_criteria(criteria),
            clamps, out, csv_out, as_json,
        )  # fmt: skip
        return
    if not math.isfinite(direction):
        fail(f"--direction = {direction!r}: expected degrees")
    wind_grid = parse_range(winds, "--winds")
    if wind_grid.min() < 0.0:
        fail(f"--winds = {winds!r}: a mean wind speed must be zero or positive")
    if wind_grid.max() > SWEEP_TOP:
        fail(f"--winds = {winds!r}: at most {SWEEP_TOP:g} m/s, the highest wind searched")
    torque_grid = parse_range(torques, "--torques")
    masses = [parse_mass(m) for m in loads.split(",") if m.strip()]
    if not masses:
        fail(f"--loads = {loads!r}: give at least one mass")
    rad = math.radians(direction)
    top = float(torque_grid.max())
    cons = console()
    with user_errors():
        spec = load_crane(crane)
        with cons.status(f"simulating {wind_grid.size * torque_grid.size * len(masses)} runs"):
            env = operating_envelope(spec, wind_grid, torque_grid, masses, rad)
            onset: dict[tuple[float, float], float | None] = {}
            sweeps = []
            if liftoff:
                far = np.linspace(0.0, SWEEP_TOP, 31)
                for m in masses:
                    for deg in (direction, direction + 90.0):
                        rad_k = math.radians(deg)
                        onset[m, deg] = liftoff_wind_speed(spec, top, m, rad_k, SWEEP_TOP)
                        ratios = wind_sweep(spec, far, top, m, rad_k)
                        sweeps.append((f"{m / 1000:g} t, wind at {deg:g} deg", far, ratios))
    sliding = [trolley_sliding_wind(spec, m, rad) for m in masses]
    fig = envelope_figure(
        env.wind_speeds,
        env.torques,
        masses,
        env.ratio,
        spec.safety,
        f"{spec.name}: safe operating envelope, wind at {direction:g} deg "
        f"(sweeps at {torque_grid.max():,.0f} N*m)",
        sweeps=sweeps,
        sliding=sliding,
    )
    save_figure(fig, out)
    if as_json:
        data = env.to_json() | {
            "crane": spec.name,
            "liftoff_wind_speed": [
                {"payload_mass": m, "direction_deg": d, "wind_speed": v}
                for (m, d), v in onset.items()
            ],
            "sliding_wind_speed": [
                {"payload_mass": m, "direction_deg": direction, "wind_speed": _finite(v)}
                for m, v in zip(masses, sliding, strict=True)
            ],
            "figure": str(out),
        }
        typer.echo(json.dumps(data, indent=2))
        return
    for k, mass in enumerate(masses):
        table = Table(title=f"minimum wheel load / nominal, gate {mass / 1000:g} t")
        table.add_column("wind [m/s]", justify="right")
        for t in torque_grid:
            table.add_column(f"{t:,.0f} N*m", justify="right")
        for i, v in enumerate(wind_grid):
            table.add_row(f"{v:g}", *(f"{env.ratio[k, i, j]:.3f}" for j in range(torque_grid.size)))
        cons.print(table)
        for (m, deg), speed in onset.items():
            if m != mass:
                continue
            where = (
                f"a wheel lifts from a mean wind of {speed:.1f} m/s"
                if speed is not None
                else f"no wheel lifts up to {SWEEP_TOP:g} m/s"
            )
            cons.print(f"  wind at {deg:g} deg, {top:,.0f} N*m: {where}", markup=False)
        slide = sliding[k]
        if math.isfinite(slide):
            cons.print(
                f"  wind at {direction:g} deg: the trolley slides along the girder from "
                f"{slide:.1f} m/s (what its drive can brake, {spec.trolley.adhesion:g} x its "
                "driven wheels' loads)",
                markup=False,
            )
    cons.print(f"wrote {out}", markup=False)
