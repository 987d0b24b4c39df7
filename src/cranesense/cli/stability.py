"""``cranesense stability``: the portal's statics for a hoisted load and a trolley position."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from cranesense.cli._common import console, fail, user_errors
from cranesense.cli.envelope import parse_mass
from cranesense.physics.simulation import nominal_wheel_loads_for
from cranesense.report.envelope_figure import save_figure
from cranesense.report.stability_figure import stability_figure
from cranesense.safety import stability as st
from cranesense.spec import CraneSpec, load_crane

PLOT_LABELS = {
    "+x": "across the rails, towards rail B (+x)",
    "-x": "across the rails, towards rail A (-x)",
    "+y": "along the rails, towards end 2 (+y)",
    "-y": "along the rails, towards end 1 (-y)",
}


def stability(
    crane: Annotated[str | None, typer.Option("--crane", metavar="NAME|FILE")] = None,
    load: Annotated[
        str, typer.Option("--load", help="Hoisted gate mass (t or kg), e.g. 20t; 0: no gate.")
    ] = "0",
    trolley_at: Annotated[
        float, typer.Option("--trolley-at", help="Trolley position from mid-span [m].")
    ] = 0.0,
    out: Annotated[Path, typer.Option("--out", metavar="PNG")] = Path("stability.png"),
    plot: Annotated[
        bool, typer.Option("--plot/--no-plot", help="Draw margin against wind speed.")
    ] = True,
    max_wind: Annotated[
        float, typer.Option("--max-wind", help="Largest wind speed of the plot [m/s].")
    ] = 0.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Corner loads at rest and the critical wind speeds for overturning and sliding.

    Statics (steady wind at the crane's reference height, no gusts, no inertia): where the
    portal's stabilising moment equals the wind's overturning moment about the leeward rail or
    the leeward end, and where the brakes (and clamps) of gantry and trolley let go.
    """
    gate = parse_mass(load, "--load")
    if not math.isfinite(trolley_at):
        fail(f"--trolley-at = {trolley_at!r}: expected metres from mid-span")
    if not (math.isfinite(max_wind) and max_wind >= 0.0):
        fail(f"--max-wind = {max_wind!r}: a wind speed must be zero or positive")
    with user_errors():
        spec = load_crane(crane)
    if not spec.gantry.has_portal:
        fail(f"crane {spec.name!r} has no portal: its [gantry] lacks span, base and the rest")
    travel = spec.trolley.travel_range
    if travel is not None and not travel[0] <= trolley_at <= travel[1]:
        fail(
            f"--trolley-at = {trolley_at:g} m is outside the trolley's travel range "
            f"[{travel[0]:g}, {travel[1]:g}] m of crane {spec.name!r}"
        )
    data = stability_json(spec, gate, trolley_at)
    if plot:
        top = max_wind or _plot_top(data["critical_wind"])
        winds = np.linspace(0.0, top, 161)
        hoisted = data["payload_mass"]
        margins = {
            PLOT_LABELS[d]: st.stability_margin(spec, winds, d, trolley_at, hoisted)
            for d in st.DIRECTIONS
        }
        cw = data["critical_wind"]
        sliding = {
            "gantry slides (brakes)": cw["slide_braked"] or math.inf,
            "gantry slides (clamps)": cw["slide_clamped"] or math.inf,
            "trolley slides (brakes)": cw["trolley_slide_braked"] or math.inf,
        }
        fig = stability_figure(
            winds,
            margins,
            spec.safety,
            f"{spec.name}: gate {gate / 1000:g} t, trolley at {trolley_at:+g} m from mid-span",
            sliding,
        )
        save_figure(fig, out)
        data["figure"] = str(out)
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    _print(data, spec)


def stability_json(spec: CraneSpec, gate: float, trolley_at: float) -> dict[str, Any]:
    """The contract's JSON: corner loads, critical winds, payload mass, trolley position."""
    hoisted = gate + spec.hoist.lifting_beam_mass
    wheels = nominal_wheel_loads_for(spec, hoisted)
    critical = st.critical_winds(spec, hoisted, trolley_at, wheels)
    ga = spec.gantry
    return {
        "crane": spec.name,
        "corner_loads": st.static_corner_loads(spec, trolley_at, hoisted),
        "critical_wind": {k: (v if math.isfinite(v) else None) for k, v in critical.items()},
        "payload_mass": hoisted,
        "gate_mass": gate,
        "trolley_position": trolley_at,
        "reference_height": spec.aerodynamics.reference_height,
        "height_profile": spec.aerodynamics.height_profile,
        "stabilising_moment": {
            d: st.stabilising_moment(spec, d, trolley_at, hoisted) for d in st.DIRECTIONS
        },
        "weight": float(sum(st.static_corner_loads(spec, trolley_at, hoisted).values())),
        "span": ga.span,
        "base": ga.base,
        "limits": {
            "stability_margin_warning": spec.safety.stability_margin_warning,
            "stability_margin_alarm": spec.safety.stability_margin_alarm,
        },
    }


def _plot_top(critical: dict[str, float | None]) -> float:
    values = [v for v in critical.values() if v is not None]
    return float(min(120.0, max(40.0, 1.2 * max(values, default=40.0))))


def _print(data: dict[str, Any], spec: CraneSpec) -> None:
    cons = console()
    cons.print(
        f"{spec.name}: {data['payload_mass'] / 1000:g} t on the rope (gate "
        f"{data['gate_mass'] / 1000:g} t), trolley at {data['trolley_position']:+g} m "
        "from mid-span",
        markup=False,
    )
    loads = ", ".join(f"{c} {v / 1000:,.1f} kN" for c, v in data["corner_loads"].items())
    cons.print(f"  corner loads at rest: {loads}", markup=False)
    names = {
        "overturn_across_rails": "portal tips across the rails",
        "overturn_along_rails": "portal tips along the rails",
        "slide_braked": "gantry slides on its brakes",
        "slide_clamped": "gantry slides with its rail clamps set",
        "trolley_slide_braked": "trolley slides on its brakes",
    }
    cons.print(
        f"  critical steady wind at {data['reference_height']:g} m "
        f"(height profile {data['height_profile']}):",
        markup=False,
    )
    for key, text in names.items():
        v = data["critical_wind"][key]
        cons.print(f"    {text:<40} {'never' if v is None else f'{v:6.1f} m/s'}", markup=False)
    if "figure" in data:
        cons.print(f"wrote {data['figure']}", markup=False)
