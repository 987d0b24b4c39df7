"""``cranesense fusion-eval``: the plant with a fault against the nominal model, through the
data-model fusion loop (docs/fusion.md)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Annotated

import typer

from cranesense.cli._common import console, err_console, fail, user_errors

DEFAULT_FAULT = "settlement=RL:0.005"


def _cache() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "cranesense" / "fusion"


def _params(model: Path) -> dict:
    """The constructor parameters of a model folder ({} where there is no readable model)."""
    from cranesense.surrogate.artifact import ArtifactError, read_meta

    try:
        return dict(read_meta(model).get("params", {}))
    except ArtifactError:
        return {}


def _default_model(log) -> tuple[Path, Path]:
    """A small ``fast`` model on a 200-run hypercube, made once into the cache folder."""
    cache = _cache()
    data, model = cache / "lhs200", cache / "model-fast"
    if not (data / "manifest.json").is_file():
        log.print(f"no --model: simulating a 200-run design into {data} (once)")
        cmd = [
            sys.executable,
            "-m",
            "cranesense.cli.main",
            "doe",
            "lhs",
            "--runs",
            "200",
            "--out",
            str(data),
            "--workers",
            "1",
        ]
        if subprocess.run(cmd, stdout=subprocess.DEVNULL).returncode != 0:
            fail(f"could not simulate the training design into {data}")
    if _params(model).get("impacts") != "cut":  # none yet, or one trained on whole runs
        from cranesense.surrogate import train_fast

        log.print(f"no --model: training a fast surrogate into {model} (once, about 4 min)")
        train_fast(data, model, max_time=240.0)
    return model, data


def fusion_eval(
    fault: Annotated[
        list[str] | None,
        typer.Option(
            help="Plant fault, repeatable: settlement=RL:0.005, gate-mass=1.2, "
            "gate-area=1.3, stiffness=0.8, sensor=rail_gap_RL:stuck."
        ),
    ] = None,
    duration: Annotated[float, typer.Option(help="Plant seconds to run.", min=20.0)] = 600.0,
    onset: Annotated[float, typer.Option(help="Plant time the fault appears [s].", min=0.0)] = 60.0,
    model: Annotated[
        Path | None,
        typer.Option(help="Surrogate folder; default: a cached fast model.", metavar="MODEL_DIR"),
    ] = None,
    dataset: Annotated[
        Path | None,
        typer.Option(
            help="The model's training dataset (the retraining's history).", metavar="DATASET_DIR"
        ),
    ] = None,
    speed: Annotated[
        float, typer.Option(help="Plant seconds per wall second (0: unpaced).", min=0.0)
    ] = 5.0,
    seed: Annotated[int, typer.Option(help="Seeds the moves, gusts and sensor noise.")] = 0,
    plot: Annotated[Path, typer.Option(help="Error-over-time figure (PNG).")] = Path(
        "fusion-eval.png"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="Print the figures as JSON.")] = False,
) -> None:
    """Run the plant with a fault against the nominal model: physics alone, surrogate alone
    and the fused estimate, with drift detection, retraining and the model swap."""
    from cranesense.fusion.experiment import plot_result, run_experiment
    from cranesense.fusion.plant import check_sensor_faults
    from cranesense.fusion.retrain import load_history
    from cranesense.scenario import FaultError, parse_faults
    from cranesense.spec import load_crane
    from cranesense.surrogate import ArtifactError, DatasetError, load_model

    log = err_console()
    try:
        faults = parse_faults(fault or [DEFAULT_FAULT], onset=onset)
        check_sensor_faults(faults)
    except FaultError as exc:
        fail(str(exc))
    if onset >= duration:
        fail(f"onset {onset:g} s is not before the end of the run ({duration:g} s)")
    with user_errors():
        crane = load_crane()
        if model is None:
            model, auto_data = _default_model(log)
            dataset = dataset or auto_data
        try:
            surrogate = load_model(model, spec_hash=crane.spec_hash())
        except (ArtifactError, OSError, ValueError) as exc:
            fail(str(exc))
        history = None
        if dataset is not None:
            try:
                history = load_history(surrogate, dataset)
            except DatasetError as exc:
                fail(str(exc))
        log.print(f"plant: {faults.label()} from {onset:g} s, {duration:g} s at {speed:g}x")
        res = run_experiment(surrogate, crane, faults, duration, seed, history=history, speed=speed)
        plot_result(res, plot)
    s = res.summary
    if as_json:
        typer.echo(json.dumps(_clean(s), indent=1))
        return
    out = console()
    out.print(f"fault: {s['fault']} (from {onset:g} s); figure: {plot}")
    out.print("  time [s]  physics alone  surrogate alone  fused   window error")
    step = max(1, len(res.cycle_time) // 30)
    for i in range(0, len(res.cycle_time), step):
        out.print(
            f"  {res.cycle_time[i]:8.0f}  {100 * res.physics[i]:12.1f}%  "
            f"{100 * res.surrogate[i]:14.1f}%  {100 * res.fused[i]:5.1f}%  "
            f"{res.window_error[i]:8.3f}"
        )
    for e in res.events:
        out.print(f"  {e.time:8.1f} s  {e.kind}: {e.message}")
    when = "after the swap" if s["swapped_at"] is not None else "over the faulty period"
    out.print(
        f"wheel-load error {when} (fraction of nominal): physics {_f(s['physics_error'])}, "
        f"surrogate {_f(s['surrogate_error'])}, fused {_f(s['fused_error'])}"
    )
    out.print(
        f"detected at {s['detected_at']} s, swapped at {s['swapped_at']} s, "
        f"false alarms {s['false_alarms']}"
    )


def _f(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.4f}"


def _clean(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
