"""CPU cost of the live advice: 50 cranes, every sample through the advisor, advice each second.

Each crane sends ``--rate`` samples a second (wind speed and direction with gusts, hoisted
mass); every sample goes through :meth:`cranesense.advisory.Advisor.update` (the wind alarm
and the minute of wind history), and each crane gets a new advice once a second from the
precomputed table. Prints the process CPU time per second of sensor time, as a fraction of one
core, with the per-sample and per-advice costs. The service's own figure (5,000 datagrams/s
with the advisor wired in) is the lead's to run. Run: ``python benchmarks/bench_advisory.py``.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from cranesense.advisory import Advisor
from cranesense.advisory.table import table_for
from cranesense.spec import load_crane


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cranes", type=int, default=50)
    parser.add_argument("--rate", type=float, default=100.0, help="samples per crane per s")
    parser.add_argument("--seconds", type=float, default=120.0, help="sensor time simulated")
    args = parser.parse_args()

    crane = load_crane()
    advisor = Advisor(crane, table_for(crane))
    rng = np.random.default_rng(0)
    n = int(args.seconds * args.rate)
    t = np.arange(n) / args.rate
    means = rng.uniform(5.0, 30.0, args.cranes)
    wind = means[:, None] * (1.0 + 0.2 * rng.standard_normal((args.cranes, n)))
    direction = rng.uniform(-np.pi, np.pi, args.cranes)
    mass = rng.choice([1500.0, 21500.0], args.cranes)
    samples = [
        [
            {"wind_speed": float(wind[c, k]), "wind_direction": float(direction[c]),
             "payload_mass": float(mass[c])}
            for k in range(n)
        ]
        for c in range(args.cranes)
    ]  # fmt: skip

    advice = 0
    refresh = 0.0
    clock = time.perf_counter
    start = time.process_time()
    for k in range(n):
        now = float(t[k])
        for c in range(args.cranes):
            t0 = clock()
            if advisor.update(c, samples[c][k], now) is not None:
                refresh += clock() - t0
                advice += 1
    cpu = time.process_time() - start

    updates = n * args.cranes
    print(f"machine: {platform.machine()}, python {platform.python_version()}")
    print(f"{args.cranes} cranes x {args.rate:g} samples/s for {args.seconds:g} s of sensor time")
    print(f"updates: {updates:,} ({args.cranes * args.rate:,.0f}/s), advice issued: {advice:,}")
    print(f"CPU {cpu:.2f} s = {cpu / args.seconds:.1%} of one core (timing included)")
    print(f"per update, refreshes spread over them: {cpu / updates * 1e6:.1f} us")
    print(f"per advice (a refresh from a minute of history): {refresh / advice * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
