"""The settlement experiment through the real service, and how many fused cranes one core holds.

1. Settlement: the fusion plant with a fault (default 5 mm under RL from 60 s, 600 s of moves)
   played over UDP on 127.0.0.1 into a :class:`~cranesense.stream.service.CraneService` whose
   cranes run the data-model fusion loop (:class:`~cranesense.fusion.bank.FusionBank`), paced at
   ``--speed`` times real time. The fused wheel loads the service judged on are scored against
   the plant's true loads (mean absolute error over the wheels, fraction of the nominal load),
   with the surrogate alone and the physics model alone beside them; detection and swap times
   are the service's stored events.
2. Capacity: K fault-free plant cranes in real time for S seconds: datagrams lost and the
   receipt-to-verdict latency, for each K of ``--cranes``.

With ``--background N``, N fault-free plant cranes play in real time from another process
(``cranesense emulate plant``) beside the settlement crane, and the latency is split by whether
the settlement crane's retraining was running.

Usage: ``python benchmarks/bench_service_fusion.py MODEL_DIR [DATASET_DIR] [--speed 5]
[--cranes 5,10,20] [--seconds 20] [--capacity-only] [--background 49]``.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from array import array
from pathlib import Path

import numpy as np

from common import cpu_name
from cranesense.fusion.bank import FusionBank
from cranesense.fusion.plant import Plant
from cranesense.scenario import parse_faults
from cranesense.spec import load_crane
from cranesense.store.process import StoreProcess
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator
from cranesense.stream.service import VERDICT_COLUMNS, CraneService, ServiceConfig


class RecordingService(CraneService):
    """The service, keeping every fused step it judged (sensor time, fused, surrogate)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.record: dict[int, list[tuple[float, np.ndarray, np.ndarray]]] = {}
        # wall, latency, retraining per verdict: in arrays of machine numbers, since a list of
        # a million tuples makes the interpreter's full collections (and so the stalls) long
        self.timeline = (array("d"), array("d"), array("b"))
        self._retraining = False

    def _fusion_verdict(self, cid, f, *args):
        if cid == 1:  # the settlement crane
            est = f.estimate
            self.record.setdefault(cid, []).append(
                (est.time, est.wheel_loads.copy(), est.surrogate[:4].copy())
            )
        if cid == 1:  # the settlement crane's retraining, whichever crane's verdict follows
            self._retraining = f.retraining
        return super()._fusion_verdict(cid, f, *args)

    def _emit(self, *args, **kwargs):
        # the latency sum, not len(_latencies): that deque stops growing at 100,000
        before = self.metrics.counts.latency_sum
        super()._emit(*args, **kwargs)
        if self.metrics.counts.latency_sum != before:
            for column, value in zip(
                self.timeline,
                (time.perf_counter(), self._latencies[-1], self._retraining),
                strict=True,
            ):
                column.append(value)


def _service(bank, crane, folder: Path) -> tuple[RecordingService, StoreProcess]:
    # the store's writer in a process of its own, as `cranesense serve` runs it
    store = StoreProcess(folder / "svc.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS))
    config = ServiceConfig(listen=("127.0.0.1", 0), http=None, stale_periods=50.0)
    return RecordingService(bank, crane, store, config), store


class FullCollections:
    """Wall-clock spans of the interpreter's full (generation 2) garbage collections."""

    def __init__(self) -> None:
        self.spans: list[tuple[float, float]] = []
        self._start = 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if info.get("generation") != 2:
            return
        if phase == "start":
            self._start = time.perf_counter()
        else:
            self.spans.append((self._start, time.perf_counter()))

    def __enter__(self) -> FullCollections:
        gc.callbacks.append(self)
        return self

    def __exit__(self, *exc) -> None:
        gc.callbacks.remove(self)


async def settlement(
    model, crane, history, faults, duration, onset, speed, folder, background: int = 0
) -> dict:
    run = Plant(crane, parse_faults(faults, onset=onset), model_rate=model.sample_rate_).run(
        duration
    )
    emulator = Emulator.from_plant(run, crane_ids=[1])
    bank = FusionBank(model, crane, history=history)
    service, store = _service(bank, crane, folder)
    await service.start()
    # as `cranesense serve` does after start-up: a full collection then walks only what was
    # made since, not the libraries, the model and this script's plant run
    gc.collect()
    gc.freeze()
    others = None
    if background:  # fault-free plant cranes from another process, in real time
        host, port = service.listen_address
        others = subprocess.Popen(
            [
                sys.executable, "-m", "cranesense.cli.main", "emulate", "plant",
                "--cranes", str(background), "--crane-id", "100",
                "--duration", f"{duration / speed + 60:.0f}", "--to", f"{host}:{port}",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        await asyncio.sleep(20.0)  # the plant is simulated before it sends
    wall = time.perf_counter()
    with FullCollections() as collections:
        sent = await emulator.play(service.listen_address, speed=speed)
        await asyncio.sleep(0.5)
    latency = service.latency_quantiles()
    if others is not None:
        others.kill()
        others.wait()
    await service.stop()
    wall = time.perf_counter() - wall
    events = [e for e in store.events() if e["source"] == 1]
    committed = store.committed["samples"]
    store.close()

    rec = service.record[1]
    t_sensor = np.array([r[0] for r in rec])
    start = t_sensor[0] - (emulator.times[0] + run.time[0])  # the first sample steps at once
    t = t_sensor - start
    j = np.clip(np.searchsorted(run.time, t - 1e-6), 0, run.time.size - 1)
    nominal = float(np.mean(run.nominal))
    fused = np.array([r[1] for r in rec])
    alone = np.array([r[2] for r in rec])

    def err(x: np.ndarray) -> np.ndarray:
        return np.mean(np.abs(x - run.truth[j]), axis=1) / nominal

    def when(kind: str) -> float | None:
        for e in events:
            if e["kind"] == kind and e["detail"]["sensor_time"] - start >= onset:
                return float(e["detail"]["sensor_time"] - start)
        return None

    detected, swapped = when("drift"), when("swapped")
    walls = np.frombuffer(service.timeline[0], dtype=np.float64)
    lat = np.frombuffer(service.timeline[1], dtype=np.float64)
    busy = np.frombuffer(service.timeline[2], dtype=np.int8).astype(bool)

    def p99(sel: np.ndarray) -> float | None:
        return 1e3 * float(np.quantile(lat[sel], 0.99)) if sel.any() else None

    t_wall0 = float(walls[0])
    windows = _other_windows(walls, lat, busy)
    worst = [(walls[k], lat[k], bool(busy[k])) for k in np.argsort(-lat)[:5]]
    full_gc = [(round(a - t_wall0, 2), round(1e3 * (b - a), 1)) for a, b in collections.spans]
    after = (t >= (swapped if swapped is not None else onset)) & run.faulty[j]
    return {
        "fault": faults,
        "background_cranes": background,
        "plant_seconds": duration,
        "wall_seconds": wall,
        "datagrams_sent": sent,
        "samples_committed": committed,
        "steps_judged": len(rec),
        "detected_at": detected,
        "swapped_at": swapped,
        "events": [(e["kind"], e["detail"].get("message")) for e in events],
        "fused_error": float(np.mean(err(fused)[after])),
        "surrogate_error": float(np.mean(err(alone)[after])),
        "physics_error": float(
            np.mean(np.mean(np.abs(run.physics[j] - run.truth[j]), axis=1)[after]) / nominal
        ),
        "latency_p50_ms": 1e3 * latency["p50"],
        "latency_p99_ms": 1e3 * latency["p99"],
        "latency_p99_ms_retraining": p99(busy),
        "latency_p99_ms_not_retraining": p99(~busy),
        # the p99 of every other stretch of the run as long as the retraining: its own spread
        "latency_p99_ms_other_windows": windows,
        "worst_latencies": [(round(w - t_wall0, 2), round(1e3 * v, 1), r) for w, v, r in worst],
        # (seconds from the first verdict, milliseconds): a stall that is a full collection
        "full_collections": full_gc,
        "tracked_objects": len(gc.get_objects()),
    }


def _other_windows(walls: np.ndarray, lat: np.ndarray, busy: np.ndarray) -> dict | None:
    """Median and largest p99 [ms] over the run's stretches as long as the retraining that do
    not overlap it (from 5 s in, past the start-up), and how many there were."""
    if not busy.any():
        return None
    t = walls - walls[0]
    on = t[busy]
    start, end = float(on[0]), float(on[-1])
    length = end - start
    if length <= 0:
        return None
    p99s = [
        1e3 * float(np.quantile(lat[(t >= a) & (t < a + length)], 0.99))
        for a in np.arange(5.0, t[-1] - length, length)
        if (a + length <= start or a >= end) and ((t >= a) & (t < a + length)).any()
    ]
    if not p99s:
        return None
    return {"median": float(np.median(p99s)), "max": max(p99s), "windows": len(p99s)}


async def capacity(model, crane, cranes: int, seconds: float, folder: Path) -> dict:
    bank = FusionBank(model, crane)
    service, store = _service(bank, crane, folder)
    await service.start()
    run = Plant(crane, model_rate=model.sample_rate_, seed=1).run(seconds)
    emulator = Emulator.from_plant(run, crane_ids=range(1, cranes + 1))
    gc.collect()
    gc.freeze()  # as `cranesense serve` does after start-up
    cpu0 = time.process_time()
    wall = time.perf_counter()
    sent = await emulator.play(service.listen_address, speed=1.0)
    await asyncio.sleep(0.5)
    wall = time.perf_counter() - wall
    cpu = time.process_time() - cpu0
    latency = service.latency_quantiles()
    accepted = service.accepted
    await service.stop()
    store.close()
    return {
        "cranes": cranes,
        "datagrams_per_s": sent / seconds,
        "lost": sent - accepted,
        "latency_p50_ms": 1e3 * latency["p50"],
        "latency_p99_ms": 1e3 * latency["p99"],
        "cpu_share": cpu / wall,
    }


def main() -> None:
    from cranesense.fusion.retrain import load_history
    from cranesense.surrogate import load_model

    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("dataset", nargs="?")
    ap.add_argument("--fault", action="append", default=None)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--onset", type=float, default=60.0)
    ap.add_argument("--speed", type=float, default=5.0)
    ap.add_argument("--cranes", default="5,10,20")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--out", default="/tmp/bench-service-fusion.json")
    ap.add_argument("--capacity-only", action="store_true", help="skip the settlement run")
    ap.add_argument(
        "--background",
        type=int,
        default=0,
        help="fault-free plant cranes sent from another process during the settlement run",
    )
    args = ap.parse_args()

    crane = load_crane()
    model = load_model(args.model, spec_hash=crane.spec_hash())
    history = load_history(model, args.dataset) if args.dataset else None
    faults = args.fault or ["settlement=RL:0.005"]
    print(f"{cpu_name()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "settlement"
        folder.mkdir()
        res = {}
        if not args.capacity_only:
            res = asyncio.run(
                settlement(
                    model,
                    crane,
                    history,
                    faults,
                    args.duration,
                    args.onset,
                    args.speed,
                    folder,
                    args.background,
                )
            )
            gc.unfreeze()
            print(json.dumps(res, indent=1, default=str))
        rows = []
        for k in (int(v) for v in args.cranes.split(",") if v):
            (Path(tmp) / f"c{k}").mkdir()
            rows.append(asyncio.run(capacity(model, crane, k, args.seconds, Path(tmp) / f"c{k}")))
            gc.unfreeze()
            r = rows[-1]
            print(
                f"{k:3d} fused cranes: {r['datagrams_per_s']:7.0f} datagrams/s, lost {r['lost']}, "
                f"p50 {r['latency_p50_ms']:.1f} ms, p99 {r['latency_p99_ms']:.1f} ms, "
                f"CPU {100 * r['cpu_share']:.0f}% of a core"
            )
    for name in ("physics_error", "surrogate_error", "fused_error") if res else ():
        v = res[name]
        print(f"{name}: {'n/a' if not math.isfinite(v) else f'{100 * v:.1f}%'}")
    Path(args.out).write_text(json.dumps({"settlement": res, "capacity": rows}, default=str))


if __name__ == "__main__":
    main()
