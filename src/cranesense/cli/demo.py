"""``cranesense demo``: the paper's hazard, a calm day and a storm, with figures."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.text import Text

from cranesense.cli import runfile
from cranesense.cli._common import console, user_errors
from cranesense.cli.assess import assess_run_file
from cranesense.cli.render import print_assessment
from cranesense.cli.simulate import ensure_folder, resolve_crane, run_scenario
from cranesense.report import save_run_figure
from cranesense.spec import load_crane, load_scenario, scenario_names

DEMO_SCENARIOS: tuple[str, ...] = ("paper-hazard", "calm", "storm-gust")
"""Built-in scenarios the demo runs, in order; missing ones are skipped with a note."""


def demo(
    out: Annotated[
        Path, typer.Option("--out", metavar="DIR", help="Folder for the runs and figures.")
    ] = Path("cranesense-demo"),
    service: Annotated[
        bool,
        typer.Option(
            "--service/--no-service",
            help="Also train a fast surrogate and play paper-hazard through the real service.",
        ),
    ] = True,
) -> None:
    """Simulate the demo scenarios, assess them, draw one figure each; then run the service."""
    cons = console()
    with user_errors():
        ensure_folder(out)
        available = scenario_names()
        written: list[Path] = []
        for name in DEMO_SCENARIOS:
            if name not in available:
                cons.print(Text(f"note: built-in scenario {name!r} is not available; skipped"))
                continue
            sc = load_scenario(name)
            crane = resolve_crane(sc, None, name)
            result, wall = run_scenario(sc, crane)
            run_path = runfile.save_result(out / f"{name}.parquet", result)
            rf = runfile.load_run(run_path)  # assess what was written, as `assess` would
            a = assess_run_file(rf)
            print_assessment(cons, a, crane.safety, f"{name} on {crane.name}")
            title = f"{name}: {sc.description}\nverdict {a.verdict.value}"
            png = save_run_figure(
                out / f"{name}.png", rf.channels, rf.nominal_wheel_load, crane.safety, title
            )
            cons.print(Text(f"  {sc.duration:g} s simulated in {wall:.2f} s", style="dim"))
            cons.print()
            written += [run_path, png]
    cons.print(Text(f"wrote {len(written)} files to {out}/:"))
    for path in written:
        cons.print(Text(f"  {path}"))
    if service:
        from cranesense.cli.demo_service import run_through_service

        cons.print()
        with user_errors():
            run_through_service(load_crane(None), out / "service", cons)
