"""Speed of the MuJoCo prototype next to the reduced-order model.

Prints the real-time factor (simulated seconds per wall-clock second) of the same 10 s
``paper-hazard`` run on both models, one core each, and their ratio; then the prototype's
batch throughput with ``mujoco.rollout`` on 1 and 2 threads (varied scenarios, as the design of
experiments would run them). Run: ``python benchmarks/bench_prototype.py [--batch 16]``.
A benchmark, not a test: on a shared machine the numbers move with the load (printed).
"""

from __future__ import annotations

import argparse
import os
import platform

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import mujoco

from common import best_of, cpu_name, varied
from cranesense.physics.simulation import simulate as simulate_reduced
from cranesense.prototype import simulate, simulate_batch
from cranesense.spec import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"machine: {cpu_name()}, {os.cpu_count()} cores (load average {load:.1f}), "
        f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}"
    )
    hazard = load_scenario("paper-hazard")
    simulate_reduced(hazard)  # compile or load the cached kernels
    simulate(hazard.replace(duration=0.1))
    reduced = best_of(args.repeat, lambda: simulate_reduced(hazard))
    proto = best_of(args.repeat, lambda: simulate(hazard))
    rtf_r, rtf_p = hazard.duration / reduced, hazard.duration / proto
    print(f"{hazard.duration:.0f} s paper-hazard, one core:")
    for label, wall, rtf in (
        ("reduced-order model (RK4, 2 ms)", reduced, rtf_r),
        ("MuJoCo prototype (implicitfast, 1 ms)", proto, rtf_p),
    ):
        print(f"  {label:38s} {wall:6.3f} s wall, real-time factor {rtf:6.0f}x")
    print(f"  the prototype is {rtf_r / rtf_p:.1f} times slower")
    scenarios = varied(args.batch)
    total = sum(s.duration for s in scenarios)
    walls = {}
    for threads in (1, 2):
        walls[threads] = best_of(1, lambda t=threads: simulate_batch(scenarios, threads=t))
        print(
            f"prototype batch of {args.batch} varied scenarios ({total:.0f} s simulated), "
            f"mujoco.rollout on {threads} thread(s): {walls[threads]:.2f} s wall, "
            f"{total / walls[threads]:.0f}x real time"
        )
    print(f"  2 threads / 1 thread: {walls[1] / walls[2]:.2f}x")


if __name__ == "__main__":
    main()
