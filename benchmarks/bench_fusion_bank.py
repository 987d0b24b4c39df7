"""Cost of one fused crane-step in :class:`~cranesense.fusion.bank.FusionBank`, in-process.

Usage: ``python benchmarks/bench_fusion_bank.py MODEL_DIR [--cranes 50] [--seconds 20]``.
Plays plant streams (faults among them: settlement, a spiking gap sensor, rope-tension
dropouts; readings at their own rates) into one bank, all cranes in one call per model step,
and prints the wall time per crane-step (the filters, the batched surrogate, the correction and
the verification; no network, no store). Run it against another checkout's ``src`` (the same
command with another ``PYTHONPATH``) to compare before and after.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

from common import cpu_name
from cranesense.fusion.bank import MOVE_CHANNEL, FusionBank
from cranesense.fusion.loop import FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.scenario import PlantFaults, SensorFault, parse_faults
from cranesense.spec import load_crane
from cranesense.surrogate import load_model


def streams(crane, rate: float, seconds: float) -> list[list]:
    spiky = (
        SensorFault("rail_gap_FL", "spike", 0.05, start=1.0),
        SensorFault("rope_tension", "dropout", 0.2, start=2.0),
    )
    cases = [
        PlantFaults(),
        parse_faults(["settlement=RL:0.005"]),
        PlantFaults(sensors=spiky),
        parse_faults(["gate-mass=1.2"]),
    ]
    out = []
    for i, faults in enumerate(cases):
        run = Plant(crane, faults, model_rate=rate, seed=i).run(seconds)
        out.append(
            [
                replace(s, readings={**s.readings, MOVE_CHANNEL: (float(m),)}, new_move=False)
                for s, m in zip(run.samples(), run.move, strict=True)
            ]
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("--cranes", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    crane = load_crane()
    model = load_model(args.model, spec_hash=crane.spec_hash())
    rate = float(model.sample_rate_)
    plays = streams(crane, rate, args.seconds)
    n = min(len(p) for p in plays)
    keys = list(range(1, args.cranes + 1))
    # retraining off: this measures the verdict path, not the background worker
    bank = FusionBank(model, crane, FusionConfig(retrain_mode="thread", collect=1e9))
    warm = 25
    for j in range(warm):
        bank.fuse(keys, [plays[k % len(plays)][j] for k in keys])
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    for j in range(warm, n):
        bank.fuse(keys, [plays[k % len(plays)][j] for k in keys])
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    steps = (n - warm) * len(keys)
    bank.close()
    print(f"{cpu_name()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print(
        f"{args.cranes} cranes x {n - warm} model steps: {1e6 * wall / steps:.1f} us per "
        f"crane-step wall, {1e6 * cpu / steps:.1f} us CPU; one step of all cranes "
        f"{1e3 * wall / (n - warm):.2f} ms ({rate:g} Hz model: "
        f"{100 * wall / (n - warm) * rate:.0f}% of a core in real time)"
    )


if __name__ == "__main__":
    main()
