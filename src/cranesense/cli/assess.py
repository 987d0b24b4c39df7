"""``cranesense assess``: the safety verdict of a run file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from cranesense.cli._common import console, fail, user_errors
from cranesense.cli.render import print_assessment
from cranesense.cli.runfile import RunFile, load_run
from cranesense.safety import Assessment, Operation, assess_operation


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
    """:func:`assess_operation` on a run file: Table 3 and the storm criteria, with its
    nominal loads, its crane and the operation its scenario describes."""
    try:
        with user_errors():
            operation = Operation.of(rf.scenario(), rf.crane)
        return assess_operation(rf.channels, rf.nominal_wheel_load, rf.crane, operation)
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
