"""``cranesense doe`` (a design of experiments into a dataset) and ``cranesense doe-report``."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import numpy as np
import pyarrow.parquet as pq
import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from cranesense.cli._common import RUN_FAILED, console, err_console, fail, user_errors
from cranesense.doe.dataset import DatasetError, DatasetReport, DatasetWriter, read_manifest
from cranesense.doe.designs import DESIGNS, Design, make_design
from cranesense.doe.layout import DESIGN_FILE
from cranesense.doe.parallel import ExecutionError, make_executor
from cranesense.doe.runner import MODELS, RunOptions
from cranesense.doe.space import FACTOR_NAMES, DesignError
from cranesense.spec import load_crane

INTERRUPTED = 130
"""Exit code after Ctrl-C (128 + SIGINT), as a shell reports it."""


@contextmanager
def doe_errors() -> Iterator[None]:
    """:func:`user_errors` plus the design and dataset errors, as one line with exit code 2."""
    with user_errors():
        try:
            yield
        except (DesignError, DatasetError) as exc:
            fail(str(exc))


def doe(
    design: Annotated[str, typer.Argument(metavar="DESIGN", help=f"Design: {', '.join(DESIGNS)}.")],
    out: Annotated[
        Path, typer.Option("--out", metavar="DATASET_DIR", help="Dataset folder to write.")
    ],
    runs: Annotated[
        int | None, typer.Option("--runs", metavar="N", help="Runs (lhs; the paper has 48).")
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the design and gusts.")] = 0,
    model: Annotated[
        str, typer.Option("--model", help=f"Model: {' or '.join(MODELS)}.")
    ] = "reduced",
    workers: Annotated[
        int | None,
        typer.Option("--workers", metavar="K", help="Local processes; default all cores."),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            metavar="ADDRESS",
            help="Dask scheduler (tcp://host:8786): run on that cluster instead.",
        ),
    ] = None,
    crane: Annotated[str | None, typer.Option("--crane", metavar="NAME|FILE")] = None,
    ranges: Annotated[
        list[str] | None,
        typer.Option(
            "--range",
            metavar="NAME=MIN:MAX",
            help=f"Factor range, repeatable, SI or with a unit (0:20t, 0:90deg); "
            f"factors: {', '.join(FACTOR_NAMES)}.",
        ),
    ] = None,
    duration: Annotated[
        float, typer.Option("--duration", help="Seconds simulated per run.")
    ] = 10.0,
    output_rate: Annotated[
        float, typer.Option("--output-rate", help="Samples per second [Hz].")
    ] = 50.0,
    turbulence: Annotated[
        str, typer.Option("--turbulence", help="none, paper, kaimal or davenport.")
    ] = "paper",
    intensity: Annotated[
        float, typer.Option("--intensity", help="Turbulence intensity (std / mean).")
    ] = 0.1,
    ramp: Annotated[
        float, typer.Option("--ramp", help="Seconds the torque and wind take to ramp up.")
    ] = 3.0,
    batch: Annotated[
        int | None, typer.Option("--batch", metavar="B", help="Most runs per task.")
    ] = None,
    connect_timeout: Annotated[
        float, typer.Option("--connect-timeout", help="Seconds to reach the scheduler.")
    ] = 10.0,
) -> None:
    """Simulate a design of experiments into a training dataset folder (resumable)."""
    with doe_errors():
        spec = load_crane(crane)
        plan = make_design(design, spec, runs, seed, ranges or [])
        options = RunOptions(duration, output_rate, turbulence, intensity, ramp)
        writer = DatasetWriter(out, plan, spec, model, options)
        if writer.state == "complete":
            report = writer.run()
            _summary(report, plan, "")
            return
        if not (math.isfinite(connect_timeout) and connect_timeout > 0):
            raise DesignError(f"--connect-timeout {connect_timeout}: must be positive")
        if batch is not None and batch < 1:
            raise DesignError(f"--batch {batch}: need at least one run per task")
        executor = make_executor(workers, scheduler, connect_timeout)
        with executor as ex:
            label = ex.label
            try:
                with _progress(f"{plan.name}: {len(plan)} runs") as report_progress:
                    report = writer.run(ex, batch, report_progress)
            except ExecutionError as exc:
                fail(
                    f"{exc}; the runs written are kept: rerun the same command to resume",
                    RUN_FAILED,
                )
            except KeyboardInterrupt:
                fail(f"interrupted: rerun the same command to resume into {out}", INTERRUPTED)
    _summary(report, plan, label)


def _summary(report: DatasetReport, design: Design, label: str) -> None:
    cons = console()
    n_failed = len(report.failed)
    if report.already_complete:
        cons.print(
            f"{report.path}: complete already ({report.runs} runs, {n_failed} failed); "
            "nothing to do",
            markup=False,
            soft_wrap=True,
        )
    else:
        rate = report.simulated / report.wall_time if report.wall_time > 0 else float("inf")
        resumed = f", {report.resumed} were written before" if report.resumed else ""
        cons.print(
            f"wrote {report.path}: {report.runs} runs ({n_failed} failed{resumed}), "
            f"{report.samples:,} samples, in {report.wall_time:.1f} s "
            f"({rate:.1f} runs/s on {label})",
            markup=False,
            soft_wrap=True,
        )
    if n_failed:
        for run in sorted(report.failed):
            point = ", ".join(f"{k} = {v:g}" for k, v in design.point(run).items())
            cons.print(
                f"  run {run} failed ({point}): {report.failed[run]}", markup=False, soft_wrap=True
            )
        raise typer.Exit(RUN_FAILED)


class _RateColumn(ProgressColumn):
    """Runs per second since the bar started."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("" if speed is None else f"{speed:.1f} runs/s")


@contextmanager
def _progress(label: str) -> Iterator[Callable[[int, int], None]]:
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _RateColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
    )
    stderr = err_console()
    # off a terminal (a log, a test) the bar would only print its last frame: leave it out
    with Progress(*columns, console=stderr, transient=not stderr.is_terminal) as bar:
        task = bar.add_task(label, total=None)

        def report(done: int, total: int) -> None:
            if bar.tasks[0].total is None:
                # runs found written already do not count in the speed
                bar.reset(task, total=total, completed=done)
            else:
                bar.update(task, completed=done)

        yield report


def doe_report(
    dataset: Annotated[Path, typer.Argument(metavar="DATASET_DIR", help="A dataset folder.")],
    out: Annotated[
        Path | None,
        typer.Option("--out", metavar="FOLDER", help="Report folder; default DATASET_DIR/report."),
    ] = None,
    variance: Annotated[
        float,
        typer.Option("--variance", help="Share of the variance the essential components hold."),
    ] = 0.95,
    as_json: Annotated[bool, typer.Option("--json", help="Print the PCA as JSON.")] = False,
) -> None:
    """PCA of a dataset's input channels and coverage plots of its design (PNG)."""
    from cranesense.doe.figures import design_figure, loadings_figure, save_figure, scree_figure
    from cranesense.doe.pca import dataset_pca

    with doe_errors():
        if not (0.0 < variance <= 1.0):
            raise DesignError(f"--variance {variance}: must be in (0, 1]")
        manifest = read_manifest(dataset)
        result = dataset_pca(dataset)
        design = _read_design(dataset / DESIGN_FILE)
    target = out if out is not None else dataset / "report"
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"{target}: cannot create the report folder ({exc.strerror or exc})")
    name = f"{manifest['design']['name']} design, {manifest['runs']} runs, {manifest['model']}"
    data = result.to_json(variance) | {"dataset": str(dataset), "design": manifest["design"]}
    (target / "pca.json").write_text(json.dumps(data, indent=2) + "\n")
    failed = np.array([not s.startswith("ok") for s in design["status"]], dtype=bool)
    factors = [f for f in FACTOR_NAMES if f in design and np.unique(design[f]).size > 1]
    pictures = {
        "scree.png": scree_figure(result, variance, f"PCA of the input channels: {name}"),
        "loadings.png": loadings_figure(result, f"PCA loadings: {name}"),
        "design.png": design_figure(
            design, factors, failed, f"design coverage: {name}", manifest["design"].get("ranges")
        ),
    }
    for file, fig in pictures.items():
        save_figure(fig, target / file)
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    _print_pca(result, variance, target, list(pictures))


def _read_design(path: Path) -> dict[str, np.ndarray]:
    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a readable design file ({exc})") from None
    # a dataset from before the trolley position was a factor lacks that column only
    needed = [f for f in FACTOR_NAMES if f != "trolley_position"]
    missing = [c for c in (*needed, "status") if c not in table.column_names]
    if missing:
        raise DatasetError(f"{path}: no column {', '.join(missing)}")
    return {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}


def _print_pca(result, variance: float, target: Path, files: list[str]) -> None:
    cons = console()
    ratio = result.explained_variance_ratio
    essential = result.essential(variance)
    table = Table(title=f"explained variance ({result.samples:,} samples, standardised)")
    table.add_column("component")
    table.add_column("variance [%]", justify="right")
    table.add_column("cumulative [%]", justify="right")
    table.add_column("leading channels")
    for k, (r, c) in enumerate(zip(ratio, np.cumsum(ratio), strict=True)):
        style = "bold" if k < essential else None
        table.add_row(
            f"PC{k + 1}",
            f"{r * 100:.1f}",
            f"{c * 100:.1f}",
            ", ".join(result.leading_channels(k)),
            style=style,
        )
    cons.print(table)
    shown = min(max(essential + 1, 3), ratio.size)
    loadings = Table(title="loadings (correlation of channel and component)")
    loadings.add_column("channel")
    for k in range(shown):
        loadings.add_column(f"PC{k + 1}", justify="right")
    for j, ch in enumerate(result.channels):
        loadings.add_row(ch, *(f"{result.loadings[k, j]:+.2f}" for k in range(shown)))
    cons.print(loadings)
    if result.constant:
        cons.print(f"constant, left out: {', '.join(result.constant)}", markup=False)
    cons.print(
        f"{essential} components explain {variance * 100:g}% of the variance of "
        f"{len(result.channels)} input channels",
        markup=False,
    )
    cons.print(f"wrote {target}: pca.json, {', '.join(files)}", markup=False, soft_wrap=True)
