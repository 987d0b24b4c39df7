"""CPU of the OPC UA publisher process per second and per written value.

The OPC UA server runs as ``cranesense serve`` runs it, in a process of its own
(:class:`~cranesense.interfaces.process.PublisherProcess`), fed with synthetic verdicts for K
cranes at R Hz (default 50 at 10 Hz); one SCADA client (asyncua, Basic256Sha256 Sign&Encrypt,
in this process) subscribes to every crane's ``Verdict``, wheel loads and, where the server has
them, corner loads. After a warm-up (the cranes' nodes made, the client subscribed) the CPU of
the publisher process is taken over the measured window, with the values it wrote (its
``writes`` count) and the data changes the client received.

The synthetic verdicts: every crane SAFE, going WARNING (with a reason) for 2 s every 10 s,
staggered; wheel loads about 80 kN and corner loads about 520 kN (the hydropower-150t preset
with its 20 t gate) with a sway of ``--sway`` N amplitude at 0.3 Hz and Gaussian noise of
``--noise`` N standard deviation on each reading (a load cell's noise; default 20 N, 0.025% of
the wheel load); wind mean and gust changing slowly; the data age jittering by a few ms as the
service's does.

Run: ``python benchmarks/bench_opcua_writes.py [--cranes 50] [--rate 10] [--seconds 20]
[--sway 0] [--noise 20] [--deadband N]`` (``--deadband 0``: every change written).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import math
import os
import random
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_service import cpu_seconds

from cranesense.interfaces.opcua import OpcUaConfig, OpcUaServer
from cranesense.interfaces.process import PublisherProcess
from cranesense.interfaces.users import Users, hash_password
from tests.interfaces.conftest import crane_object, make_client_certificate, scada

URI = "urn:cranesense-bench:opcua-writes"
WHEELS = ("FL", "FR", "RL", "RR")
CORNERS = ("A1", "A2", "B1", "B2")
WHEEL_LOAD = 79_970.0
"""Static trolley wheel load of the preset with the 20 t gate [N]."""
CORNER_LOAD = 520_000.0
"""About a quarter of the preset's crane and gate weight [N]."""


def synthetic(cid: int, t: float, sway: float, noise: float, rng: random.Random) -> dict:
    """Crane `cid`'s verdict at time `t` [s] (the service's verdict dict, the fields read)."""
    phase = 0.7 * cid
    s = sway * math.sin(2 * math.pi * 0.3 * t + phase)
    warning = (t + cid) % 10.0 < 2.0
    ind = {f"wheel_load_{w}": WHEEL_LOAD + s + rng.gauss(0.0, noise) for w in WHEELS}
    ind |= {f"gantry_load_{c}": CORNER_LOAD - s + rng.gauss(0.0, noise) for c in CORNERS}
    ind |= {"lateral_offset": 0.002, "vertical_lift": 0.0, "stability_margin": 3.2}
    wind = 8.0 + 2.0 * math.sin(2 * math.pi * t / 60.0 + phase)
    return {
        "crane_id": cid,
        "verdict": "WARNING" if warning else "SAFE",
        "criteria": ["wheel_unloading"] if warning else [],
        "reasons": ["RL unloaded 12%"] if warning else [],
        "indicators": ind,
        "advice": {
            "wind_mean": round(wind, 2),
            "wind_gust": round(wind * 1.4, 2),
            "max_trolley_torque": 9000.0,
            "max_gantry_torque": 40_000.0,
            "max_speed": 0.5,
            "stop_recommended": False,
        },
        "data_age": rng.uniform(0.0, 0.01),
        "issued": time.time(),
    }


async def bench(args: argparse.Namespace, folder: Path, cert: Path, key: Path) -> dict:
    trust = cert.parent
    users = Users({"scada": hash_password("bench password")})
    extra = {}
    if args.deadband is not None:
        extra["load_deadband"] = args.deadband
    cfg = OpcUaConfig(
        "opc.tcp://127.0.0.1:0", users, trust, folder / "pki", rate=args.rate, **extra
    )
    sink = PublisherProcess(OpcUaServer(cfg))
    await sink.start()
    rng = random.Random(1)
    t0 = time.monotonic()
    stop = asyncio.Event()

    async def feed() -> None:
        k = 0
        while not stop.is_set():
            t = time.monotonic() - t0
            for cid in range(1, args.cranes + 1):
                sink.offer(cid, synthetic(cid, t, args.sway, args.noise, rng))
            k += 1
            await asyncio.sleep(max(0.0, t0 + k / args.rate - time.monotonic()))

    feeder = asyncio.create_task(feed())
    changes = 0
    try:
        async with scada(sink.url, cert, key, "scada", "bench password", URI, 60) as (c, ns):

            class Handler:
                def datachange_notification(self, node, val, data):
                    nonlocal changes
                    changes += 1

            nodes = []
            for cid in range(1, args.cranes + 1):
                crane = await crane_object(c, ns, cid, timeout=120)
                names = ["Verdict", *(f"WheelLoad{w}" for w in WHEELS)]
                names += [f"CornerLoad{k}" for k in CORNERS]
                for name in names:
                    try:
                        nodes.append(await crane.get_child(f"{ns}:{name}"))
                    except Exception:  # an older server without the corner loads
                        pass
            sub = await c.create_subscription(100, Handler())
            await sub.subscribe_data_change(nodes)
            await asyncio.sleep(args.warm_up)
            pid = sink.proc.pid
            cpu0, writes0, changes0, w0 = (
                cpu_seconds(pid),
                sink.counts["writes"],
                changes,
                time.monotonic(),
            )
            await asyncio.sleep(args.seconds)
            cpu1, writes1, changes1, w1 = (
                cpu_seconds(pid),
                sink.counts["writes"],
                changes,
                time.monotonic(),
            )
            await sub.delete()
    finally:
        stop.set()
        await feeder
        await sink.stop()
    wall = w1 - w0
    writes = writes1 - writes0
    cpu = cpu1 - cpu0
    return {
        "subscribed": len(nodes),
        "cpu_per_s": cpu / wall,
        "writes_per_s": writes / wall,
        "us_per_write": 1e6 * cpu / max(writes, 1),
        "changes_per_s": (changes1 - changes0) / wall,
        "verdicts_per_s": args.cranes * args.rate,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cranes", type=int, default=50)
    ap.add_argument("--rate", type=float, default=10.0, help="Verdicts per crane [Hz].")
    ap.add_argument("--seconds", type=float, default=20.0, help="Measured window [s].")
    ap.add_argument("--warm-up", type=float, default=3.0, help="After subscribing [s].")
    ap.add_argument("--sway", type=float, default=0.0, help="Load sway amplitude [N].")
    ap.add_argument("--noise", type=float, default=20.0, help="Load noise std [N].")
    ap.add_argument("--deadband", type=float, default=None, help="Load deadband [N].")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "trust").mkdir()
        cert, key = make_client_certificate(folder / "trust", "scada", URI, folder)
        r = asyncio.run(bench(args, folder, cert, key))
    fields = {f.name: f.default for f in dataclasses.fields(OpcUaConfig)}
    deadband = args.deadband if args.deadband is not None else fields.get("load_deadband", "none")
    print(
        f"{args.cranes} cranes at {args.rate:g} Hz ({r['verdicts_per_s']:g} verdicts/s), load "
        f"sway {args.sway:g} N, noise {args.noise:g} N, deadband {deadband} N; load average "
        f"{os.getloadavg()[0]:.2f}: publisher CPU {r['cpu_per_s']:.3f} s/s, "
        f"{r['writes_per_s']:,.0f} values written/s, {r['us_per_write']:.0f} us CPU per written "
        f"value; the client ({r['subscribed']} variables) got {r['changes_per_s']:,.0f} data "
        "changes/s"
    )


if __name__ == "__main__":
    main()
