"""``cranesense train``: fit the surrogate on a DOE dataset and save it as a model folder."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from cranesense.cli._common import console, err_console, fail
from cranesense.cli.evaluate import clean_json, print_evaluation, surrogate_errors

if TYPE_CHECKING:
    from cranesense.surrogate import TrainProgress

PRESET_NAMES = ("fast", "paper")
FEATURE_SET_NAMES = ("table1", "doe3", "table1x")
OUTPUT_SET_NAMES = ("auto", "trolley", "portal")
SWAY_INPUT_NAMES = ("auto", "on", "off")
IMPACT_NAMES = ("keep", "cut")
MODEL_KIND = "cranesense-surrogate"
""":data:`cranesense.surrogate.artifact.KIND`, repeated so that ``--help`` needs no torch."""


def _check_out(out: Path) -> None:
    """Refuse to write a model into a folder that holds something else."""
    if out.exists() and not out.is_dir():
        fail(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        meta = out / "model.json"
        try:
            ok = json.loads(meta.read_text()).get("kind") == MODEL_KIND
        except (OSError, ValueError, AttributeError):
            ok = False
        if not ok:
            fail(f"--out {out}: folder is not empty and holds no surrogate model; choose another")


def _fmt(v: float) -> str:
    return "-" if math.isnan(v) or math.isinf(v) else f"{v:.3e}"


def train(
    dataset_dir: Annotated[Path, typer.Argument(metavar="DATASET_DIR", help="A DOE dataset.")],
    out: Annotated[Path, typer.Option("--out", metavar="MODEL_DIR", help="Model folder.")],
    preset: Annotated[
        str, typer.Option("--preset", metavar="fast|paper", help="Network size.")
    ] = "fast",
    features: Annotated[
        str,
        typer.Option(
            "--features",
            metavar="table1|doe3|table1x",
            help="Input features (table1x: table1 and the trolley position trolley_x).",
        ),
    ] = "table1",
    outputs: Annotated[
        str,
        typer.Option(
            "--outputs",
            metavar="auto|trolley|portal",
            help="Outputs: the trolley's six, and the four corner loads (auto: where the "
            "dataset has them).",
        ),
    ] = "auto",
    sway_inputs: Annotated[
        str,
        typer.Option(
            "--sway-inputs",
            metavar="auto|on|off",
            help="Feed the portal's sway responses to wind, carriages and rope (auto: when "
            "the corner loads are learnt on a crane with a portal).",
        ),
    ] = "auto",
    impacts: Annotated[
        str,
        typer.Option(
            "--impacts",
            metavar="keep|cut",
            help="cut: train and score each run only up to a carriage's first end-buffer "
            "contact (the storm criteria judge the runaway).",
        ),
    ] = "keep",
    lstm_size: Annotated[
        int | None, typer.Option("--lstm-size", min=1, help="LSTM units [preset's].")
    ] = None,
    gru_size: Annotated[
        int | None, typer.Option("--gru-size", min=1, help="GRU units [preset's].")
    ] = None,
    dropout: Annotated[
        float | None, typer.Option("--dropout", min=0.0, max=0.95, help="Dropout [preset's].")
    ] = None,
    iterations: Annotated[
        int, typer.Option("--iterations", min=1, help="Most optimiser iterations.")
    ] = 5000,
    max_time: Annotated[
        float | None,
        typer.Option("--max-time", metavar="SECONDS", help="Stop training after this long."),
    ] = None,
    learning_rate: Annotated[
        float | None, typer.Option("--lr", help="Initial learning rate [preset's].")
    ] = None,
    batch_size: Annotated[int, typer.Option("--batch-size", min=1, help="Runs per batch.")] = 32,
    seed: Annotated[int, typer.Option("--seed", help="Split, weights, order, dropout.")] = 0,
    threads: Annotated[
        int | None, typer.Option("--threads", min=1, help="Torch threads [paper 2, fast 1].")
    ] = None,
    mc_samples: Annotated[
        int, typer.Option("--mc-samples", min=0, help="MC-dropout draws for the band.")
    ] = 20,
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON.")] = False,
) -> None:
    """Train the LSTM-Dropout-GRU surrogate on 80% of the runs, score it on the other 20%."""
    if preset not in PRESET_NAMES:
        fail(f"--preset {preset!r}: choose one of {', '.join(PRESET_NAMES)}")
    if features not in FEATURE_SET_NAMES:
        fail(f"--features {features!r}: choose one of {', '.join(FEATURE_SET_NAMES)}")
    if outputs not in OUTPUT_SET_NAMES:
        fail(f"--outputs {outputs!r}: choose one of {', '.join(OUTPUT_SET_NAMES)}")
    if sway_inputs not in SWAY_INPUT_NAMES:
        fail(f"--sway-inputs {sway_inputs!r}: choose one of {', '.join(SWAY_INPUT_NAMES)}")
    if impacts not in IMPACT_NAMES:
        fail(f"--impacts {impacts!r}: choose one of {', '.join(IMPACT_NAMES)}")
    if sway_inputs == "on":
        from cranesense.surrogate.features import FEATURE_SETS
        from cranesense.surrogate.sway import missing_channels

        lack = missing_channels(FEATURE_SETS[features])
        if lack:
            fail(f"--sway-inputs on: --features {features} lacks {', '.join(lack)}")
    _check_out(out)
    from cranesense.surrogate import (
        CORNER_OUTPUTS,
        IMPACT_CHANNELS,
        OUTPUTS,
        SurrogateRegressor,
        evaluate,
        optional_outputs,
        read_dataset,
        resolve_features,
        save_model,
    )

    for flag, value in (("--lr", learning_rate), ("--max-time", max_time)):
        if value is not None and not (math.isfinite(value) and value > 0):
            fail(f"{flag} {value}: must be a positive number")
    cons = console()
    model = SurrogateRegressor(
        preset=preset,
        features=features,
        outputs=outputs,
        sway_inputs=sway_inputs,
        impacts=impacts,
        lstm_size=lstm_size,
        gru_size=gru_size,
        dropout=dropout,
        max_iter=iterations,
        max_time=max_time,
        learning_rate=learning_rate,
        batch_size=batch_size,
        seed=seed,
        n_threads=threads,
    )
    columns = (
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("train {task.fields[train]}  val {task.fields[val]}  lr {task.fields[lr]}"),
        TimeElapsedColumn(),
    )
    with surrogate_errors():
        dataset = read_dataset(
            dataset_dir,
            (*resolve_features(features), *OUTPUTS),
            optional=(*optional_outputs(outputs), *IMPACT_CHANNELS),
        )
        if outputs == "portal" and not set(CORNER_OUTPUTS) <= set(dataset.channels):
            fail(f"--outputs portal: dataset {dataset_dir} has no corner loads (gantry_load_*)")
        errs = err_console()
        with Progress(*columns, console=errs) as bar:
            task = bar.add_task(f"training {preset}/{features}", total=iterations, train="-",
                                val="-", lr="-")  # fmt: skip

            def show(p: TrainProgress) -> None:
                if p.evaluated and not errs.is_terminal:
                    # no live bar in a log file: one line per validation pass instead
                    errs.print(
                        f"iteration {p.iteration}/{p.max_iter}: train {_fmt(p.train_loss)} "
                        f"val {_fmt(p.val_loss)} lr {p.learning_rate:.1e} {p.elapsed:.0f} s",
                        markup=False,
                    )
                bar.update(
                    task,
                    completed=p.iteration,
                    train=_fmt(p.train_loss),
                    val=_fmt(p.val_loss),
                    lr=f"{p.learning_rate:.1e}",
                )

            model.fit(dataset, callback=show)
        with err_console().status("scoring the held-out runs"):
            ev = evaluate(model, dataset, mc_samples=mc_samples)
        save_model(model, out, metrics=ev.to_json())
    if as_json:
        data = ev.to_json() | {
            "model": str(out),
            "training": {
                "iterations": model.n_iter_,
                "stopped": model.stopped_,
                "train_time_s": model.train_time_,
                "best_val_loss": model.best_val_loss_,
            },
        }
        typer.echo(json.dumps(clean_json(data), indent=2))
        return
    cons.print(
        f"{model.n_iter_} iterations in {model.train_time_:.1f} s (stopped: {model.stopped_}), "
        f"best validation loss {model.best_val_loss_:.3e}",
        markup=False,
    )
    print_evaluation(cons, ev, f"{out}: held-out runs, {len(ev.runs)}")
    cons.print(f"wrote {out}", markup=False)
