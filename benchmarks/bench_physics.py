"""Speed of the reduced-order model.

Prints the real-time factor (simulated seconds per wall-clock second) of one 10 s
``paper-hazard`` run and of a batch of 256 varied scenarios on one core, with the machine.
Run: ``python benchmarks/bench_physics.py [--batch 256] [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
# one core: no BLAS worker threads spinning on the other (set before numpy loads)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numba
import numpy as np

from common import best_of, cpu_name, varied
from cranesense.physics.integrators import RK4, ScipyReference
from cranesense.physics.simulation import simulate, simulate_batch
from cranesense.spec import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    print(
        f"machine: {cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, numba {numba.__version__}"
    )
    hazard = load_scenario("paper-hazard")
    t = time.perf_counter()
    simulate(hazard)
    print(f"first call (compile or load cached kernels): {time.perf_counter() - t:.2f} s")

    one = best_of(args.repeat, lambda: simulate(hazard))
    dt, _ = RK4().steps(hazard.output_rate)
    print(
        f"one {hazard.duration:.0f} s paper-hazard run, RK4 dt={dt * 1e3:.1f} ms: "
        f"{one * 1e3:.1f} ms wall, real-time factor {hazard.duration / one:,.0f}x (target 50x)"
    )

    ref = best_of(1, lambda: simulate(hazard, solver=ScipyReference()))
    print(
        f"same run with the solve_ivp reference (DOP853): {ref:.2f} s wall, "
        f"real-time factor {hazard.duration / ref:,.1f}x"
    )

    scenarios = varied(args.batch)
    total = sum(s.duration for s in scenarios)
    batch = best_of(max(1, args.repeat // 2), lambda: simulate_batch(scenarios))
    print(
        f"batch of {args.batch} varied scenarios ({total:,.0f} s simulated), one core: "
        f"{batch:.2f} s wall, aggregated real-time factor {total / batch:,.0f}x "
        f"(target 1,000x per core)"
    )


if __name__ == "__main__":
    main()
