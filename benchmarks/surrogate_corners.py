"""Held-out R^2 of the surrogate per wheel and corner load, in operation and in accidents.

A DOE run whose trolley reaches an end buffer (the design's torque ramp in a strong tail wind
drives it there at several m/s) or lifts a wheel or a portal corner is an accident: its loads
jump by many times the crane's weight within a few samples. This prints the model's held-out
R^2 on all its held-out runs and on those without such an event ("operation"), and with
``--train-operation SECONDS`` also a ``fast`` model trained on the operation runs only (split
among them as ``cranesense train`` splits), scored on its own held-out operation runs.

Run: ``python benchmarks/surrogate_corners.py DATASET_DIR MODEL_DIR [--train-operation 240]
[--iterations N] [--features SET] [--json]``; e.g. after ``cranesense doe lhs --runs 200 --out
/tmp/doe-corners`` and ``cranesense train /tmp/doe-corners --features table1x --max-time 240
--out /tmp/sur``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from cranesense.surrogate import (
    CORNER_OUTPUTS,
    OUTPUTS,
    SurrogateRegressor,
    evaluate,
    load_model,
    read_dataset,
    split_runs,
)

EVENT_CHANNELS = ("buffer_force_trolley", "buffer_force_gantry")
LOADS = (*OUTPUTS[:4], *CORNER_OUTPUTS)


def accident_runs(dataset, runs: np.ndarray) -> np.ndarray:
    """Runs with an end-buffer force, or a wheel or corner load at or below zero."""
    loads = [c for c in LOADS if c in dataset.channels]
    names = (*EVENT_CHANNELS, *loads)
    bad = []
    for r, a in zip(runs, dataset.arrays(names, runs), strict=True):
        buffer = np.abs(a[:, : len(EVENT_CHANNELS)]).max() > 0.0
        lifted = a[:, len(EVENT_CHANNELS) :].min() <= 0.0
        if buffer or lifted:
            bad.append(int(r))
    return np.array(bad, dtype=np.int64)


def scores(model, dataset, runs: np.ndarray) -> dict[str, float]:
    if runs.size == 0:
        return {}
    ev = evaluate(model, dataset, runs, mc_samples=0)
    return {n: ev.outputs[n]["r2"] for n in LOADS if n in ev.outputs} | {
        f"{n} (change)": ev.outputs[n]["r2_dynamic"] for n in LOADS if n in ev.outputs
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("model")
    ap.add_argument("--train-operation", type=float, metavar="SECONDS", default=None)
    ap.add_argument(
        "--iterations", type=int, default=5000, help="most iterations (--train-operation)"
    )
    ap.add_argument("--features", default=None, help="of the operation model [the model's]")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    model = load_model(args.model)
    channels = (*model.features_, *model.outputs_, *EVENT_CHANNELS, *OUTPUTS[:4])
    dataset = read_dataset(args.dataset, channels, optional=CORNER_OUTPUTS)
    held = model.split_.test
    bad = accident_runs(dataset, held)
    calm = np.setdiff1d(held, bad)
    every = accident_runs(dataset, dataset.runs)
    result = {
        "dataset": args.dataset,
        "model": args.model,
        "features": list(model.features_),
        "runs": int(dataset.runs.size),
        "accident_runs": int(every.size),
        "held_out": {"all": int(held.size), "operation": int(calm.size)},
        "r2_all_held_out": scores(model, dataset, held),
        "r2_operation_held_out": scores(model, dataset, calm),
    }
    if args.train_operation is not None:
        ops = np.setdiff1d(dataset.runs, every)
        split = split_runs(ops, seed=0)
        start = time.perf_counter()
        m2 = SurrogateRegressor(
            preset="fast",
            features=args.features or model.features,
            max_time=args.train_operation,
            max_iter=args.iterations,
        ).fit(dataset, split=split)
        result["operation_model"] = {
            "features": list(m2.features_),
            "runs": {
                "train": int(split.train.size),
                "val": int(split.val.size),
                "test": int(split.test.size),
            },
            "iterations": m2.n_iter_,
            "stopped": m2.stopped_,
            "seconds": round(time.perf_counter() - start, 1),
            "r2_held_out": scores(m2, dataset, split.test),
        }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(
        f"{args.model} on {args.dataset}: {result['runs']} runs, {every.size} with a buffer "
        f"impact or a lifted wheel/corner; held out {held.size}, of them {calm.size} in operation"
    )
    cols = [
        ("all held-out", result["r2_all_held_out"]),
        ("operation", result["r2_operation_held_out"]),
    ]
    if "operation_model" in result:
        cols.append(("trained on operation", result["operation_model"]["r2_held_out"]))
    print(f"{'R^2':<28}" + "".join(f"{c:>22}" for c, _ in cols))
    for key in result["r2_all_held_out"]:
        print(f"{key:<28}" + "".join(f"{d.get(key, float('nan')):>22.4f}" for _, d in cols))
    if "operation_model" in result:
        om = result["operation_model"]
        print(
            f"operation model: {om['runs']}, {om['iterations']} iterations, {om['stopped']}, "
            f"{om['seconds']} s"
        )


if __name__ == "__main__":
    main()
