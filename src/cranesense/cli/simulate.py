"""``cranesense simulate``: run a scenario and write the run file."""

from __future__ import annotations

import inspect
import re
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

from cranesense.cli import runfile
from cranesense.cli._common import console, err_console, fail, user_errors
from cranesense.physics import simulation
from cranesense.physics.simulation import RunResult
from cranesense.spec import CraneSpec, Scenario, crane_presets, load_crane, load_scenario

PROGRESS_MIN_DURATION = 60.0
"""Simulated duration [s] from which a progress bar is shown (if ``simulate`` reports)."""
MODELS: tuple[str, ...] = ("reduced", "prototype")
"""``--model`` values: the reduced-order model, or the MuJoCo digital prototype."""


def simulate(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or scenario TOML file.")],
    crane: Annotated[
        str | None,
        typer.Option(
            "--crane",
            metavar="NAME|FILE",
            help="Crane preset or crane TOML file; default the scenario's crane or "
            "hydropower-150t.",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", metavar="RUN.parquet", help="Run file; default <scenario>.parquet."),
    ] = None,
    model: Annotated[
        str,
        typer.Option(
            "--model",
            metavar="|".join(MODELS),
            help="The reduced-order model (default) or the MuJoCo digital prototype; both "
            "write the same columns.",
        ),
    ] = "reduced",
) -> None:
    """Simulate a scenario and write the run as Parquet."""
    if model not in MODELS:
        fail(f"--model {model!r}: unknown model (one of {', '.join(MODELS)})")
    with user_errors():
        sc = load_scenario(scenario)
        spec = resolve_crane(sc, crane, scenario)
        target = out if out is not None else Path(f"{safe_name(sc.name)}.parquet")
        ensure_folder(target.parent)
        result, wall = run_scenario(sc, spec, model)
        runfile.save_result(target, result)
    n = len(result.time)
    factor = sc.duration / wall if wall > 0 else float("inf")
    console().print(
        f"wrote {target}: {n} samples ({sc.duration:g} s simulated) in {wall:.2f} s wall time, "
        f"{factor:,.0f}x real time",
        markup=False,
        soft_wrap=True,
    )


def resolve_crane(sc: Scenario, crane: str | None, scenario_arg: str) -> CraneSpec:
    """The crane: the ``--crane`` option, else the scenario's ``crane``, else the default.

    A scenario file's relative crane file is looked up next to the scenario file first.
    """
    if crane is not None:
        return load_crane(crane)
    if sc.crane is None:
        return load_crane()
    named = Path(sc.crane)
    beside = Path(scenario_arg).parent / named
    if (
        sc.crane not in crane_presets()
        and not named.is_absolute()
        and Path(scenario_arg).is_file()
        and beside.is_file()
    ):
        return load_crane(beside)
    return load_crane(sc.crane)


def run_scenario(sc: Scenario, crane: CraneSpec, model: str = "reduced") -> tuple[RunResult, float]:
    """Simulate `sc` on `crane` with `model`, with a progress bar for long runs.

    Returns (result, wall s).
    """
    simulate_fn: Callable[..., RunResult] = simulation.simulate
    if model == "prototype":
        from cranesense import prototype  # MuJoCo loads only when asked for

        simulate_fn = prototype.simulate
    show = sc.duration >= PROGRESS_MIN_DURATION and accepts_progress(simulate_fn)
    with progress_bar(show, f"simulating {sc.name}") as report:
        kwargs = {"progress": report} if report is not None else {}
        start = time.perf_counter()
        result = simulate_fn(sc, crane, **kwargs)
        wall = time.perf_counter() - start
    return result, wall


def accepts_progress(fn: Callable[..., object]) -> bool:
    """Whether `fn` takes a ``progress`` keyword."""
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    p = params.get("progress")
    return p is not None and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)


@contextmanager
def progress_bar(enabled: bool, label: str) -> Iterator[Callable[[float], None] | None]:
    """A rich progress bar on stderr; yields the callback taking the fraction done."""
    if not enabled:
        yield None
        return
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TaskProgressColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=err_console(), transient=True) as bar:
        task = bar.add_task(label, total=1.0)

        def report(fraction: float) -> None:
            bar.update(task, completed=min(max(float(fraction), 0.0), 1.0))

        yield report


def safe_name(name: str) -> str:
    """`name` usable as a file name: anything but letters, digits, ``.-_`` becomes ``_``."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return cleaned or "run"


def ensure_folder(folder: Path) -> None:
    """Create `folder` (and parents); one-line error if that is impossible."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"{folder}: cannot create folder: {exc.strerror or exc}")
