"""``cranesense envelope --whole-crane``: the safe region over wind speed and direction for the
crane as a whole, and the criterion that binds in each direction.

The portal's and the carriages' criteria come from their statics under the mean wind
(:mod:`cranesense.safety.wind_envelope`: closed forms, instant); the trolley's wheel criteria
(paper Table 3) from simulated gusty runs like today's envelope's
(:func:`cranesense.doe.envelope.onset_wind_speeds`), searched only up to the statics' boundary
in each direction, since beyond it another criterion binds already.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.table import Table

from cranesense.cli._common import console, fail, user_errors
from cranesense.doe.envelope import onset_wind_speeds
from cranesense.physics.simulation import RunResult, nominal_wheel_loads_for
from cranesense.report.envelope_figure import save_figure
from cranesense.report.whole_envelope_figure import whole_envelope_figure
from cranesense.safety import assess_run
from cranesense.safety import wind_envelope as we
from cranesense.safety.verdict import Verdict
from cranesense.spec import WHEELS, CraneSpec, load_crane

FINE = 720
"""Directions of the figure's grid (the statics are exact on it; 0.5 deg)."""


def parse_criteria(text: str) -> list[str]:
    """``trolley_wheel,overturning`` (``-`` or ``_``) -> names in ``CRITERIA`` order."""
    names = {w.strip().replace("-", "_") for w in text.split(",") if w.strip()}
    unknown = sorted(names - set(we.CRITERIA))
    if unknown or not names:
        fail(
            f"--criteria = {text!r}: expected a comma list of {', '.join(we.CRITERIA)}"
            + (f" (unknown: {', '.join(unknown)})" if unknown else "")
        )
    return [c for c in we.CRITERIA if c in names]


def trolley_unsafe(spec: CraneSpec) -> Callable[[RunResult], bool]:
    """A run whose trolley criteria (Table 3) reach DANGER (or UNKNOWN: never safe)."""

    def unsafe(run: RunResult) -> bool:
        verdict = assess_run(
            run.time,
            {w: run[f"wheel_load_{w}"] for w in WHEELS},
            run["lateral_offset"],
            run["vertical_lift"],
            run.nominal_wheel_load,
            spec.safety,
        ).verdict
        return verdict.severity >= Verdict.DANGER.severity

    return unsafe


def whole_crane_envelope(
    crane: str | None,
    load: float,
    trolley_at: float,
    torque: float | None,
    directions: int,
    max_wind: float,
    criteria: list[str],
    clamps: bool,
    out: Path,
    csv_path: Path | None,
    as_json: bool,
) -> None:
    """Compute, draw and report the whole crane's envelope (options checked by the caller)."""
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
    drive = spec.advisory.trolley_torque_max if torque is None else torque
    hoisted = load + spec.hoist.lifting_beam_mass
    wheels = nominal_wheel_loads_for(spec, hoisted)
    coarse = np.radians(np.arange(directions) * 360.0 / directions)
    fine = np.radians(np.arange(FINE) * 360.0 / FINE)
    statics = [c for c in criteria if c in we.STATICS]
    on = {
        c: v
        for c, v in we.statics_onsets(spec, coarse, hoisted, trolley_at, wheels, clamps).items()
        if c in statics
    }
    on_fine = {
        c: v
        for c, v in we.statics_onsets(spec, fine, hoisted, trolley_at, wheels, clamps).items()
        if c in statics
    }
    checked = np.full(coarse.size, np.nan)
    wheel = np.full(coarse.size, np.inf)
    if "trolley_wheel" in criteria:
        bound = we.binding(on)[0] if on else np.full(coarse.size, np.inf)
        checked = np.minimum(bound, max_wind)
        cons = console()
        with cons.status("simulating the trolley's wheel criteria under gusts"):
            with user_errors():
                wheel = onset_wind_speeds(spec, coarse, checked, drive, load, trolley_unsafe(spec))
        on = {"trolley_wheel": wheel, **on}
        nearest = np.rint(fine / (2 * math.pi / directions)).astype(int) % directions
        on_fine = {"trolley_wheel": wheel[nearest], **on_fine}
    boundary, binds = we.binding(on)
    top = max_wind
    fig = whole_envelope_figure(
        fine,
        on_fine,
        top,
        f"{spec.name}: the whole crane in wind, gate {load / 1000:g} t, trolley at "
        f"{trolley_at:+g} m, gantry on its brakes{' and clamps' if clamps else ''}, "
        f"trolley driven at {drive:,.0f} N*m"
        + ("" if len(criteria) == len(we.CRITERIA) else f"\ncriteria: {', '.join(criteria)}"),
        markers=[(float(t), float(v)) for t, v, w in zip(coarse, checked, wheel, strict=True)
                 if math.isfinite(v) and v <= top and math.isinf(w)],
    )  # fmt: skip
    save_figure(fig, out)
    rows = _rows(coarse, boundary, binds, on, checked, criteria)
    if csv_path is not None:
        _write_csv(csv_path, rows, criteria)
    data = _json(spec, load, hoisted, trolley_at, drive, clamps, criteria, max_wind, rows)
    data["figure"] = str(out)
    if csv_path is not None:
        data["csv"] = str(csv_path)
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    _print(data, spec)


def _num(v: float) -> float | None:
    return round(float(v), 3) if math.isfinite(v) else None


def _rows(
    coarse: np.ndarray,
    boundary: np.ndarray,
    binds: list[str | None],
    on: dict[str, np.ndarray],
    checked: np.ndarray,
    criteria: list[str],
) -> list[dict[str, Any]]:
    rows = []
    for i, t in enumerate(coarse):
        row: dict[str, Any] = {
            "direction_deg": round(math.degrees(float(t)), 6),
            "wind_speed": _num(boundary[i]),
            "binding": binds[i],
            "onsets": {c: _num(on[c][i]) for c in criteria},
        }
        if "trolley_wheel" in criteria:
            row["trolley_wheel_checked_to"] = _num(checked[i])
        rows.append(row)
    return rows


def _json(
    spec: CraneSpec,
    load: float,
    hoisted: float,
    trolley_at: float,
    drive: float,
    clamps: bool,
    criteria: list[str],
    max_wind: float,
    rows: list[dict[str, Any]],
) -> dict[str, Any]:
    return {
        "crane": spec.name,
        "whole_crane": True,
        "gate_mass": load,
        "payload_mass": hoisted,
        "trolley_position": trolley_at,
        "trolley_torque": drive,
        "gantry_clamps": clamps,
        "trolley_hold": "drive",
        "gantry_hold": "brakes and clamps" if clamps else "brakes",
        "reference_height": spec.aerodynamics.reference_height,
        "height_profile": spec.aerodynamics.height_profile,
        "direction_convention": "deg from +x towards +y, the direction the wind blows towards",
        "criteria": criteria,
        "method": {c: ("simulation" if c == "trolley_wheel" else "statics") for c in criteria},
        "max_wind": max_wind,
        "boundary": rows,
    }


def _write_csv(path: Path, rows: list[dict[str, Any]], criteria: list[str]) -> None:
    """Direction, boundary, binding and each criterion's onset (empty where none); atomic."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["direction_deg", "wind_speed", "binding", *criteria])
    for r in rows:
        cells = [r["wind_speed"], r["binding"], *(r["onsets"][c] for c in criteria)]
        writer.writerow([r["direction_deg"], *("" if v is None else v for v in cells)])
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".csv", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        f.write(buf.getvalue())
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _print(data: dict[str, Any], spec: CraneSpec) -> None:
    cons = console()
    criteria = data["criteria"]
    table = Table(
        title=f"{spec.name}: mean wind \\[m/s] at which each criterion reaches DANGER "
        f"(at {data['reference_height']:g} m, profile {data['height_profile']})"
    )
    table.add_column("towards [deg]", justify="right")
    table.add_column("boundary", justify="right")
    table.add_column("binds")
    for c in criteria:
        table.add_column(c, justify="right")
    for r in data["boundary"]:
        cells = [r["wind_speed"], *(r["onsets"][c] for c in criteria)]
        text = ["-" if v is None else f"{v:.1f}" for v in cells]
        table.add_row(f"{r['direction_deg']:g}", text[0], r["binding"] or "-", *text[1:])
    cons.print(table)
    if "trolley_wheel" in criteria:
        cons.print(
            "  trolley_wheel '-': no DANGER in the simulated runs up to the statics' boundary "
            f"(or --max-wind {data['max_wind']:g} m/s)",
            markup=False,
        )
    cons.print(f"wrote {data['figure']}", markup=False)
    if "csv" in data:
        cons.print(f"wrote {data['csv']}", markup=False)
