"""``cranesense advise``: how hard the trolley and gantry may drive in this wind with this gate."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from cranesense.advisory.advisor import Advice, Advisor
from cranesense.advisory.lookahead import Conditions, LookAhead
from cranesense.advisory.table import Lookup, shipped_table
from cranesense.cli._common import console, fail, user_errors
from cranesense.cli.envelope import parse_mass
from cranesense.doe.envelope import operating_envelope
from cranesense.report.envelope_figure import envelope_figure, save_figure
from cranesense.spec import load_crane

PLOT_WINDS = np.linspace(0.0, 40.0, 9)
"""Mean wind speeds of the envelope plot [m/s]."""


def advise(
    wind: Annotated[float, typer.Option("--wind", help="Mean wind speed [m/s].")],
    load: Annotated[str, typer.Option("--load", help="Hoisted gate mass (t or kg), e.g. 20t.")],
    crane: Annotated[str | None, typer.Option("--crane", metavar="NAME|FILE")] = None,
    direction: Annotated[
        float, typer.Option("--direction", help="Wind direction [deg from +x].")
    ] = 0.0,
    intensity: Annotated[
        float, typer.Option("--intensity", help="Gust intensity: standard deviation / mean.")
    ] = 0.15,
    method: Annotated[
        str,
        typer.Option(
            "--method",
            help="table (what the service uses; look-ahead if the crane has none) or lookahead.",
        ),
    ] = "table",
    out: Annotated[Path, typer.Option("--out", metavar="PNG")] = Path("advise.png"),
    plot: Annotated[bool, typer.Option("--plot/--no-plot", help="Draw the envelope.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print the advice as JSON.")] = False,
) -> None:
    """Largest trolley and gantry torque and travel speed now, and whether to stop."""
    if not (math.isfinite(wind) and wind >= 0.0):
        fail(f"--wind = {wind!r}: a mean wind speed must be zero or positive")
    if not (math.isfinite(intensity) and 0.0 <= intensity <= 1.0):
        fail(f"--intensity = {intensity!r}: expected a value from 0 to 1")
    if method not in ("table", "lookahead"):
        fail(f"--method = {method!r}: expected table or lookahead")
    if not math.isfinite(direction):
        fail(f"--direction = {direction!r}: expected degrees")
    gate = parse_mass(load, "--load")
    rad = math.radians(direction)
    cons = console()
    with user_errors():
        spec = load_crane(crane)
        hoisted = gate + spec.hoist.lifting_beam_mass
        table = shipped_table(spec) if method == "table" else None
        env: Lookup | None = None
        used = "table"
        if table is None:
            used = "lookahead"
            with cons.status("look-ahead simulation"):
                la = LookAhead(spec, refine=2).advise(Conditions(wind, intensity, rad, gate))
            env = Lookup(la.max_trolley_torque, la.max_gantry_torque, la.max_speed, la.safe_at_rest)
        advisor = Advisor(spec, table=table)
        advice = advisor.advise_steady(wind, intensity, rad, hoisted, env, used)
        if plot:
            with cons.status("simulating the envelope"):
                torques = np.linspace(0.0, spec.advisory.trolley_torque_max, 6)
                grid = operating_envelope(spec, PLOT_WINDS, torques, [gate], rad)
            fig = envelope_figure(
                grid.wind_speeds,
                grid.torques,
                [gate],
                grid.ratio,
                spec.safety,
                f"{spec.name}, wind at {direction:g} deg\n"
                f"star: advised torque ({used}, gusts {intensity:.0%})",
                point=(wind, advice.max_trolley_torque, 0),
            )
            save_figure(fig, out)
    if as_json:
        data = {
            k: advice.to_json()[k]
            for k in ("max_trolley_torque", "max_gantry_torque", "max_speed", "stop_recommended")
        }
        data["reasons"] = list(advice.reasons)
        data |= {"details": advice.to_json(), "crane": spec.name}
        if plot:
            data["figure"] = str(out)
        typer.echo(json.dumps(data, indent=2))
        return
    _print(cons, advice, spec.name, gate)
    if plot:
        cons.print(f"wrote {out}", markup=False)


def _print(cons, advice: Advice, crane: str, gate: float) -> None:
    head = "STOP RECOMMENDED" if advice.stop_recommended else "may operate"
    cons.print(
        f"{crane}, gate {gate / 1000:g} t, wind {advice.wind_mean:g} m/s: {head}", markup=False
    )
    cons.print(
        f"  max trolley torque {advice.max_trolley_torque:,.0f} N*m, "
        f"max gantry torque {advice.max_gantry_torque:,.0f} N*m, "
        f"max speed {advice.max_speed:.2f} m/s ({advice.method})",
        markup=False,
    )
    pre, alarm = advice.wind_limits
    cons.print(
        f"  wind alarm {advice.wind_alarm.value}: pre-alarm {pre:.1f} m/s, alarm {alarm:.1f} m/s",
        markup=False,
    )
    if advice.stop_recommended:
        cons.print(
            f"  envelope alone: trolley {advice.envelope_trolley_torque:,.0f} N*m, "
            f"gantry {advice.envelope_gantry_torque:,.0f} N*m, "
            f"speed {advice.envelope_speed:.2f} m/s",
            markup=False,
        )
    for r in advice.reasons:
        cons.print(f"  - {r}", markup=False)
