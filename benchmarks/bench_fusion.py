"""Benchmark of the data-model fusion loop: the fault table, false alarms, loop latency.

Usage: ``python benchmarks/bench_fusion.py MODEL_DIR DATASET_DIR [--out RESULTS.json]
[--quick]``. Runs, one after the other: 5 mm settlement under each wheel, 2 mm and 8 mm under
RL, a 20% heavier gate (each 600 s, fault from 60 s, paced at 5x real time so the background
retraining spans a realistic stretch of plant time), and 30 minutes of the fault-free plant
unpaced (false alarms). Prints the markdown table of docs/fusion.md. Heavy: run it alone, niced.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

CASES = [
    ("settlement RL 5 mm", ["settlement=RL:0.005"]),
    ("settlement FL 5 mm", ["settlement=FL:0.005"]),
    ("settlement FR 5 mm", ["settlement=FR:0.005"]),
    ("settlement RR 5 mm", ["settlement=RR:0.005"]),
    ("settlement RL 2 mm", ["settlement=RL:0.002"]),
    ("settlement RL 8 mm", ["settlement=RL:0.008"]),
    ("gate 20% heavier", ["gate-mass=1.2"]),
]


def _pct(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{100 * v:.1f}%"


def main() -> None:
    from cranesense.fusion.experiment import plot_result, run_experiment
    from cranesense.fusion.loop import FusionConfig
    from cranesense.fusion.retrain import load_history
    from cranesense.scenario import parse_faults
    from cranesense.spec import load_crane
    from cranesense.surrogate import load_model

    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("dataset")
    ap.add_argument("--out", default="/tmp/bench-fusion.json")
    ap.add_argument("--figures", default="/tmp/bench-fusion")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--speed", type=float, default=5.0)
    ap.add_argument("--quiet-minutes", type=float, default=30.0)
    ap.add_argument("--only", default=None, help="run only the cases whose name contains this")
    args = ap.parse_args()

    crane = load_crane()
    model = load_model(args.model, spec_hash=crane.spec_hash())
    history = load_history(model, args.dataset)
    figures = Path(args.figures)
    results = {}
    for name, spec in CASES:
        if args.only and args.only not in name:
            continue
        res = run_experiment(
            model,
            crane,
            parse_faults(spec, onset=60.0),
            args.duration,
            history=history,
            speed=args.speed,
        )
        plot_result(res, figures / f"{name.replace(' ', '-').replace('%', '')}.png")
        results[name] = res.summary
        s = res.summary
        print(
            f"{name}: physics {_pct(s['physics_error'])} surrogate {_pct(s['surrogate_error'])} "
            f"fused {_pct(s['fused_error'])} detected {s['detected_at']} swapped "
            f"{s['swapped_at']}",
            flush=True,
        )
    if args.quiet_minutes > 0 and not args.only:
        quiet = run_experiment(
            model,
            crane,
            parse_faults([]),
            60.0 * args.quiet_minutes,
            history=history,
            speed=0.0,
            config=FusionConfig(retrain_mode="thread"),
        )
        results["fault-free"] = quiet.summary
        print(
            f"fault-free {args.quiet_minutes:g} min: false alarms "
            f"{quiet.summary['false_alarms']}, fused {_pct(quiet.summary['fused_error'])}, "
            f"surrogate {_pct(quiet.summary['surrogate_error'])}",
            flush=True,
        )
    Path(args.out).write_text(json.dumps(results, indent=1, default=lambda v: None))

    print(
        "\n| fault | physics alone | surrogate alone | fused (after swap) | reduction vs physics "
        "| exceeded / detected / swapped [s] | p99 step, idle / retraining [ms] |"
    )
    print("| --- | ---: | ---: | ---: | ---: | --- | --- |")
    for name, s in results.items():
        red = s.get("reduction_vs_physics")
        lat = (
            f"{s['latency_p99_ms']:.2f} / {s['latency_p99_retraining_ms']:.2f}"
            if s["latency_p99_retraining_ms"]
            else f"{s['latency_p99_ms']:.2f} / -"
        )
        print(
            f"| {name} | {_pct(s['physics_error'])} | {_pct(s['surrogate_error'])} | "
            f"{_pct(s['fused_error'])} | {_pct(red)} | {s['exceeded_at']} / {s['detected_at']}"
            f" / {s['swapped_at']} | {lat} |"
        )


if __name__ == "__main__":  # the retraining worker is spawned: guard the entry point
    main()
