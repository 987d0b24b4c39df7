"""``cranesense report``: the paper's figures and Table 5 for a run file or a stored crane."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from cranesense.cli._common import console, fail, user_errors
from cranesense.cli.assess import assess_run_file
from cranesense.cli.runfile import load_run
from cranesense.report.html import paper_figures, render_report, write_report
from cranesense.safety import assess_frame
from cranesense.spec import WHEELS, load_crane
from cranesense.store.database import StoreError
from cranesense.store.open import open_store
from cranesense.store.postgres import is_postgres_url


def stored_channels(
    db: str | Path,
    crane_id: int,
    start: float,
    end: float,
    station: str | None = None,
    password_file: Path | None = None,
) -> tuple[dict, dict]:
    """A crane's stored samples with the verdict that followed each, as run-like channels.

    Wheel loads, offsets and nominal loads come from the verdicts (the model's estimate); the
    measured channels from the samples. Times are seconds from the first sample.
    """
    fleet = is_postgres_url(str(db))
    if fleet and station is None:
        fail("--db postgresql://... needs --station NAME (the fleet holds many)")
    if not fleet and not Path(db).is_file():
        fail(f"--db {db}: no such database")
    try:
        store = open_store(db, station=station, password_file=password_file, readonly=True)
        try:
            samples = store.samples(crane_id, start, end, station=station)
            verdicts = [
                v
                for v in store.verdicts(crane_id, start - 1.0, end + 60.0, station=station)
                if v.get("wheel_load_FL") is not None
            ]
        finally:
            store.close()
    except StoreError as exc:
        fail(str(exc))
    if not samples or not verdicts:
        where = f" of station {station}" if station else ""
        fail(
            f"--db {store.path}: no judged samples of crane {crane_id}{where} "
            f"between {start:g} and {end:g}"
        )
    v_time = np.array([v["time"] for v in verdicts])
    received = np.array([s["received_time"] for s in samples])
    pick = np.minimum(np.searchsorted(v_time, received - 1e-6), len(verdicts) - 1)
    t = np.array([s["sensor_time"] for s in samples])
    channels = {"time": t - t[0]}
    for name in ("wind_speed", "theta", "trolley_torque", "rope_tension"):
        channels[name] = np.array([np.nan if s.get(name) is None else s[name] for s in samples])
    for name in (*(f"wheel_load_{w}" for w in WHEELS), "lateral_offset", "vertical_lift"):
        channels[name] = np.array([verdicts[k][name] for k in pick], dtype=float)
    nominal = {}
    for w in WHEELS:
        values = [v.get(f"nominal_wheel_load_{w}") for v in verdicts]
        values = [x for x in values if x is not None]
        nominal[w] = float(np.median(values)) if values else math.nan
    return channels, nominal


def report(
    run: Annotated[Path | None, typer.Argument(metavar="[RUN.parquet]")] = None,
    out: Annotated[Path, typer.Option("--out", help="The HTML report.")] = Path("report.html"),
    png: Annotated[Path | None, typer.Option("--png", metavar="DIR", help="Also PNGs.")] = None,
    db: Annotated[
        str | None,
        typer.Option(
            "--db",
            metavar="FILE|postgresql://USER@HOST:PORT/DB",
            help="A service's SQLite database, or the fleet's PostgreSQL.",
        ),
    ] = None,
    station: Annotated[
        str | None, typer.Option("--station", help="The crane's station (needed for PostgreSQL).")
    ] = None,
    db_password_file: Annotated[
        Path | None,
        typer.Option("--db-password-file", help="With PostgreSQL: a file holding the password."),
    ] = None,
    crane_id: Annotated[int | None, typer.Option("--crane", help="Crane id in the db.")] = None,
    start: Annotated[float, typer.Option("--from", help="Unix time [s].")] = -math.inf,
    end: Annotated[float, typer.Option("--to", help="Unix time [s].")] = math.inf,
    spec: Annotated[
        str | None,
        typer.Option("--spec", metavar="NAME|FILE", help="Crane spec for --db (limits)."),
    ] = None,
) -> None:
    """Write the report of a run file, or of one crane's stored data (--db --crane)."""
    if (run is None) == (db is None):
        fail("give either RUN.parquet or --db DB --crane N")
    if run is not None:
        given = {
            "--crane": crane_id is not None,
            "--from": start != -math.inf,
            "--to": end != math.inf,
            "--spec": spec is not None,
            "--station": station is not None,
            "--db-password-file": db_password_file is not None,
        }
        if any(given.values()):
            named = ", ".join(k for k, v in given.items() if v)
            fail(f"{named}: for --db only (a run file holds its crane and its whole run)")
    if not start < end:
        fail(f"--from {start:g} --to {end:g}: --from must be before --to")
    if run is not None:
        with user_errors():
            rf = load_run(run)
        a = assess_run_file(rf)
        channels, nominal, limits = rf.channels, rf.nominal_wheel_load, rf.crane.safety
        crane_spec = rf.crane
        crane, scenario = rf.crane.model_dump(mode="json"), rf.scenario().model_dump(mode="json")
        title = f"cranesense report: {rf.scenario_name} on {rf.crane.name}"
    else:
        if crane_id is None:
            fail("--db needs --crane N (the crane id)")
        with user_errors():
            spec_obj = load_crane(spec)
        channels, nominal = stored_channels(db, crane_id, start, end, station, db_password_file)
        limits = spec_obj.safety
        crane_spec = spec_obj
        try:
            a = assess_frame(channels, nominal, limits)
        except ValueError as exc:
            fail(f"--db {db}: cannot assess crane {crane_id}: {exc}")
        crane, scenario = spec_obj.model_dump(mode="json"), None
        source = f"station {station}" if is_postgres_url(db) else Path(db).name
        title = f"cranesense report: crane {crane_id} from {source}"
    figures = paper_figures(channels, nominal, limits, crane_spec)
    write_report(out, render_report(title, channels, a, limits, crane, scenario, figures))
    lines = [f"wrote {out} (verdict {a.verdict.value})"]
    if png is not None:
        png.mkdir(parents=True, exist_ok=True)
        for key, png_bytes in figures.items():
            (png / f"{key}.png").write_bytes(png_bytes)
        lines.append(f"wrote {len(figures)} PNGs to {png}/")
    for line in lines:
        console().print(line, markup=False)
