"""The service's own cost per datagram and per verdict, in one process, without the network.

K cranes of a scenario (default paper-hazard: every crane judged DANGER, the costliest verdicts)
are framed by the emulator, then fed step by step to a :class:`CraneService`'s receive path
(batch decode, sessions) and its model-step batch (surrogate, criteria, advice, verdicts), with
the clock set to each step's time. The store takes the rows and drops them, so the figures are the
service's Python alone: what a batch of K cranes costs the verdict path, free of the VM's noise
that a real-time run through sockets adds. The heap is frozen after set-up, as ``serve`` does.

With ``--contend`` each run is repeated beside a process that keeps another core busy, as the
store's writer and the emulator do in a live run: on a virtual machine whose cores share a
physical one (or its caches), the same Python then costs more per datagram.

With ``--fusion`` the cranes send the fusion plant's stream (``cranesense emulate plant``) to a
fusion bank (``serve --fusion``); with ``--pair`` each run is repeated as two copies at once,
each held to its own core, as two workers of ``serve --workers 2`` run: what sharing the
machine costs the verdict path itself; with ``--retrainer`` the fusion bank's retraining worker
starts just before the timed steps, as ``serve`` starts it, so that what its start-up takes from
the verdict path is in the figures (run under ``taskset -c 0`` to share one core with it).

Run: ``python benchmarks/bench_service_path.py MODEL_DIR [--cranes 150] [--steps 400]
[--repeat 3] [--contend] [--fusion] [--pair] [--retrainer]``; compare two versions of the code with
``PYTHONPATH=OTHER/src`` in the same hour.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import functools
import gc
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from cranesense.advisory.advisor import Advisor
from cranesense.cli.emulate import resolve_crane
from cranesense.cli.serve import load_estimator, load_fusion
from cranesense.fusion.plant import Plant, plant_channels
from cranesense.scenario import parse_faults
from cranesense.spec import load_crane, load_scenario
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator, state_channels
from cranesense.stream.portal import portal_channels
from cranesense.stream.service import CraneService, ServiceConfig

WARM_UP = 50
"""Sample steps before the timing starts (first advice, model state)."""


class DroppingStore:
    """Takes the service's rows and counts them."""

    def __init__(self) -> None:
        self.committed = {"samples": 0}
        self.samples = self.verdicts = self.events = 0

    def add_samples(self, rows) -> None:
        self.samples += len(rows)

    def add_verdicts(self, rows) -> None:
        self.verdicts += len(rows)

    def add_event(self, row) -> None:
        self.events += 1


def run_once(
    model: str,
    scenario: str,
    cranes: int,
    steps: int,
    fusion: bool = False,
    retrainer: bool = False,
) -> dict[str, float]:
    if fusion:  # the plant's sensors at their own rates, as `cranesense emulate plant`
        spec = load_crane("hydropower-150t")
        plant = Plant(spec, parse_faults([]), seed=0)
        duration = (steps + WARM_UP) / 100.0 + 1.0
        emulator = Emulator.from_plant(plant.run(duration), range(1, cranes + 1), None, None, 0)
        estimator = load_fusion(model, spec, None)
    else:
        sc = load_scenario(scenario)
        spec = resolve_crane(sc, None, scenario)
        channels = portal_channels(spec, state_channels(sc, plant_channels(sc, spec)))
        emulator = Emulator(channels, 100.0, range(1, cranes + 1), None)
        estimator = load_estimator(model, spec, 100.0)
    by_step: dict[int, list[bytes]] = {}
    for t, _, data in emulator.datagrams(1.7e9):
        by_step.setdefault(round(t * 100), []).append(data)
    order = sorted(by_step)[: steps + WARM_UP]
    if len(order) < steps + WARM_UP:
        raise SystemExit(f"{scenario} has {len(order)} sample steps, {steps + WARM_UP} needed")
    if fusion and retrainer:
        estimator.start()  # as serve starts it: its start-up overlaps the timed steps
    store = DroppingStore()
    now = [0.0]
    service = CraneService(
        estimator,
        spec,
        store,  # type: ignore[arg-type]
        ServiceConfig(http=None, stale_periods=50),
        clock=lambda: now[0],
        advisor=Advisor(spec),
    )
    _ = service.advisor.table  # loaded before the clock starts

    async def feed() -> dict[str, float]:
        gc.collect()
        gc.freeze()
        receive = judge = 0.0
        verdicts0 = 0
        for j, k in enumerate(order):
            if j == WARM_UP:
                receive = judge = 0.0
                verdicts0 = store.verdicts
            now[0] = k / 100
            t0 = time.perf_counter()
            rows = []
            for msg in proto.decode_batch(by_step[k], None):
                row = service._admit(msg, now[0])
                if row is not None:
                    rows.append(row)
            store.add_samples(rows)
            t1 = time.perf_counter()
            if service._batch is not None:  # judged here, not by the loop's timer
                service._batch.cancel()
            if service._due:
                service._process()
            t2 = time.perf_counter()
            receive += t1 - t0
            judge += t2 - t1
        datagrams = steps * cranes
        verdicts = store.verdicts - verdicts0
        return {
            "receive_us_per_datagram": 1e6 * receive / datagrams,
            "judge_us_per_verdict": 1e6 * judge / max(verdicts, 1),
            "total_us_per_datagram": 1e6 * (receive + judge) / datagrams,
            "verdicts": verdicts,
        }

    try:
        return asyncio.run(feed())
    finally:
        gc.unfreeze()
        if fusion:
            estimator.close()


@contextlib.contextmanager
def busy_core(on: bool):
    """A process spinning on another core while the block runs (nothing when ``on`` is False)."""
    if not on:
        yield
        return
    spin = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)  # started and scheduled
        yield
    finally:
        spin.kill()
        spin.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--scenario", default="paper-hazard")
    ap.add_argument("--cranes", type=int, default=150)
    ap.add_argument("--steps", type=int, default=400, help="sample steps timed (100 Hz)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--contend", action="store_true", help="repeat each run beside a busy core as well"
    )
    ap.add_argument("--fusion", action="store_true", help="the fusion plant and bank")
    ap.add_argument(
        "--pair", action="store_true", help="repeat each run as two copies, one per core"
    )
    ap.add_argument(
        "--retrainer",
        action="store_true",
        help="with --fusion: start the retraining worker as serve does, just before the timing",
    )
    ap.add_argument("--copy", type=int, help=argparse.SUPPRESS)  # a --pair copy's core
    args = ap.parse_args()
    once = functools.partial(
        run_once,
        str(args.model),
        args.scenario,
        args.cranes,
        args.steps,
        args.fusion,
        args.retrainer,
    )
    if args.copy is not None:
        os.sched_setaffinity(0, {args.copy})
        print(json.dumps(once()), flush=True)
        return
    ways = ["alone"]
    if args.contend:
        ways.append("beside a busy core")
    if args.pair:
        ways.append("two copies at once")
    for r in range(args.repeat):
        for way in ways:
            if way == "two copies at once":
                results = pair(sys.argv[1:])
            else:
                with busy_core(way != "alone"):
                    results = [once()]
            for f in results:
                core = f["total_us_per_datagram"] * 1e-6 * args.cranes * 100.0
                print(
                    f"run {r + 1}, {way}: {args.cranes} cranes, {args.steps} sample steps, "
                    f"{f['verdicts']} verdicts: receive {f['receive_us_per_datagram']:.1f} us "
                    f"per datagram, judge {f['judge_us_per_verdict']:.1f} us per verdict; "
                    f"{f['total_us_per_datagram']:.1f} us per datagram in all, {core:.0%} of a "
                    "core at 100 Hz",
                    flush=True,
                )


def pair(argv: list[str]) -> list[dict[str, float]]:
    """This benchmark's run as two processes at once, held to cores 0 and 1."""
    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2:
        raise SystemExit("--pair needs two cores")
    argv = [a for a in argv if a not in ("--pair", "--contend")]
    copies = [
        subprocess.Popen(
            [sys.executable, __file__, *argv, "--repeat", "1", "--copy", str(core)],
            stdout=subprocess.PIPE,
            text=True,
        )
        for core in cores[:2]
    ]
    out = []
    for c in copies:
        text, _ = c.communicate()
        if c.returncode != 0:
            raise SystemExit(f"a --pair copy failed (exit {c.returncode})")
        out.append(json.loads(text.strip().splitlines()[-1]))
    return out


if __name__ == "__main__":
    main()
