"""``cranesense evaluate``: a trained surrogate's accuracy on a dataset, with figures."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from cranesense.cli._common import console, err_console, fail

if TYPE_CHECKING:
    from cranesense.surrogate import Evaluation

# the surrogate (torch, onnxruntime) is imported inside the commands: every other command of
# the console script would otherwise pay seconds of start-up for it

_SCALE = {"lateral_offset": (1e3, "mm"), "vertical_lift": (1e3, "mm")}


@contextmanager
def surrogate_errors() -> Iterator[None]:
    """Dataset and model-folder problems as one ``error:`` line (exit code 2)."""
    from cranesense.surrogate import ArtifactError, DatasetError

    try:
        yield
    except (DatasetError, ArtifactError) as exc:
        fail(str(exc))


def _num(v: Any, fmt: str, k: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v * k, fmt)


def metrics_table(ev: Evaluation, title: str) -> Table:
    """Per-output metrics; wheel and corner loads in kN, offsets in mm."""
    table = Table(title=title)
    for col in ("output", "R^2", "R^2 of change", "RMSE", "max error", "RMSE / nominal",
                "max / nominal", "in 95% band"):  # fmt: skip
        table.add_column(col, justify="left" if col == "output" else "right")
    for name, m in ev.outputs.items():
        k, unit = _SCALE.get(name, (1e-3, "kN"))
        table.add_row(
            name,
            _num(m.get("r2"), ".4f"),
            _num(m.get("r2_dynamic"), ".4f"),
            f"{_num(m['rmse'], '.3g', k)} {unit}",
            f"{_num(m['max_error'], '.3g', k)} {unit}",
            _num(m.get("rmse_rel_nominal"), ".2%"),
            _num(m.get("max_error_rel_nominal"), ".2%"),
            _num(m.get("coverage"), ".1%"),
        )
    p = ev.pooled
    table.add_row(
        "pooled (scaled)",
        _num(p["r2"], ".4f"),
        "",
        _num(p["rmse"], ".3g"),
        _num(p["max_error"], ".3g"),
        "",
        "",
        _num(p.get("coverage"), ".1%"),
    )
    return table


def print_evaluation(cons: Console, ev: Evaluation, title: str) -> None:
    """The metrics table, the corner loads' summary where the model has them, and the lift-off
    detection line."""
    cons.print(metrics_table(ev, title))
    c = ev.pooled.get("corners")
    if c is not None:
        cons.print(
            f"corner loads: R^2 {c['r2_min']:.4f} at the worst corner (mean {c['r2_mean']:.4f}), "
            f"R^2 of change from rest {c['r2_dynamic_min']:.4f} at the worst",
            markup=False,
        )
    e = ev.events
    cons.print(
        f"lift-off ({e['criterion']}): {e['runs_with_liftoff']} of {e['runs']} runs, "
        f"{e['detected']} detected, {e['missed']} missed, {e['false_alarms']} false alarms",
        markup=False,
    )


def clean_json(obj: Any) -> Any:
    """NaN and infinities -> null, so the output is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    return obj


def evaluate(
    model_dir: Annotated[Path, typer.Argument(metavar="MODEL_DIR", help="A trained model.")],
    dataset_dir: Annotated[Path, typer.Argument(metavar="DATASET_DIR", help="A DOE dataset.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
    plots: Annotated[
        Path | None,
        typer.Option("--plots", metavar="DIR", help="Figure folder [MODEL_DIR/evaluation]."),
    ] = None,
    mc_samples: Annotated[
        int, typer.Option("--mc-samples", min=0, help="MC-dropout draws for the band (0: none).")
    ] = 30,
) -> None:
    """Score a surrogate on its held-out runs (all runs of a dataset it never saw), with figures.

    Figures show the worst and the median run: predicted against actual over time.
    """
    from cranesense.surrogate import IMPACT_CHANNELS, check_dataset, load_model, read_dataset
    from cranesense.surrogate import evaluate as score
    from cranesense.surrogate.plots import save_trace_figure

    cons = console()
    with surrogate_errors():
        model = load_model(model_dir)
        dataset = read_dataset(
            dataset_dir, (*model.features_, *model.outputs_), optional=IMPACT_CHANNELS
        )
        check_dataset(model, dataset)
        seen = dataset.fingerprint == model.dataset_fingerprint_
        runs = model.split_.test if seen else dataset.runs
        scope = "held-out runs" if seen else "all runs (a dataset the model never saw)"
        with err_console().status(f"scoring {len(runs)} runs"):
            ev = score(model, dataset, runs, scope=scope, mc_samples=mc_samples)
    folder = plots if plots is not None else model_dir / "evaluation"
    written = []
    for label, trace in ev.traces.items():
        where = scope.split(" (")[0]
        title = (
            f"{model.preset} preset, {len(model.features_)} features: {label} of {where}"
            f" (run {trace.run}, scaled RMSE {trace.score:.3g})"
        )
        written.append(str(save_trace_figure(trace, folder / f"surrogate-{label}.png", title)))
    if as_json:
        data = ev.to_json() | {
            "model": str(model_dir),
            "dataset": str(dataset_dir),
            "figures": written,
        }
        typer.echo(json.dumps(clean_json(data), indent=2))
        return
    print_evaluation(cons, ev, f"{model_dir}: {scope}, {len(runs)} runs")
    for path in written:
        cons.print(f"wrote {path}", markup=False)
