"""``cranesense assess``: the safety verdict of a run file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from cranesense.cli._common import console, fail, user_errors
from cranesense.cli.render import print_assessment
from cranesense.cli.runfile import RunFile, load_run
from cranesense.safety import Assessment, assess_frame


def assess(
    run: Annotated[Path, typer.Argument(metavar="RUN.parquet", help="Run file to assess.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the assessment as JSON.")] = False,
) -> None:
    """Assess a run against the crane's safety limits (exit code 0 for any verdict)."""
    with user_errors():
        rf = load_run(run)
    a = assess_run_file(rf)
    if as_json:
        typer.echo(json.dumps(assessment_json(rf, a), indent=2))
        return
    title = f"{rf.scenario_name} on {rf.crane.name}  ({rf.path})"
    print_assessment(console(), a, rf.crane.safety, title)


def assess_run_file(rf: RunFile) -> Assessment:
    """:func:`assess_frame` on a run file with its nominal loads and the crane's limits."""
    try:
        return assess_frame(rf.channels, rf.nominal_wheel_load, rf.crane.safety)
    except ValueError as exc:
        fail(f"{rf.path}: cannot assess: {exc}")


def assessment_json(rf: RunFile, a: Assessment) -> dict[str, Any]:
    """:meth:`Assessment.to_json` plus the run file, scenario, crane and limits."""
    return {
        **a.to_json(),
        "run": str(rf.path),
        "scenario": rf.scenario_name,
        "crane": rf.crane.name,
        "spec_hash": rf.metadata.get("cranesense.spec_hash"),
        "limits": rf.crane.safety.model_dump(mode="json"),
    }
