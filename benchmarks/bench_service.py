"""Load and fuzz figures of ``cranesense serve`` over real UDP on 127.0.0.1.

1. Ceiling: the raw asyncio UDP receive rate on this machine (a bare counting protocol).
2. Load: K cranes at 100 Hz for S seconds against a running service (separate processes):
   datagrams lost, receipt-to-verdict latency p50/p99, the service's CPU use over the run and,
   while the stream flows, with its store's writer and the emulator (which shares the cores).
3. Highest sustainable rate: more cranes until datagrams are lost or p99 exceeds 20 ms.
4. Fuzz: N malformed datagrams interleaved with a valid stream, with an HMAC key: the service
   must stay up, store every valid sample and count every rejection by reason.

Run: ``python benchmarks/bench_service.py --model MODEL_DIR|gaps [--cranes 50] [--seconds 60]
[--fusion] [--workers N [--steering kernel|dispatcher]] [--plant] [--ramp 60,70,...]
[--fuzz N]`` (``--ramp ''`` and ``--fuzz 0`` skip those parts; ``--fusion --plant`` is the fused
fleet of issue 15).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

from cranesense.fusion.plant import plant_channels
from cranesense.scenario import scenario_toml
from cranesense.spec import load_scenario
from cranesense.store.database import SQLiteStore
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator

CLI = [sys.executable, "-m", "cranesense.cli.main"]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (workers, the store's writer)."""
    parent: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(stat.parent.name)] = int(fields[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += [c for c, pp in parent.items() if pp == p]
    return out


def is_writer(pid: int) -> bool:
    """Whether ``pid`` is a store's writer process (``python -m cranesense.store.process``)."""
    try:
        return b"cranesense.store.process" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def sending_cpu(
    proc: subprocess.Popen, base: str, tree: list[int], writer: list[int], period: float = 0.5
) -> dict[str, float]:
    """Shares of a core while the emulator ``proc`` sends: the service with its children
    (``tree``), its writer and the emulator, over one window, from a second after the service
    first counts the stream (the emulator's start-up, its imports and the plant's run, left
    out) to nine tenths of the way to its end; waits for the emulator's end."""
    first = health(base)["accepted"]
    marks: list[tuple[float, float, float, float]] = []
    started: float | None = None
    while proc.poll() is None:
        try:
            now = (time.monotonic(), tree_cpu(tree), tree_cpu(writer), cpu_seconds(proc.pid))
        except OSError:  # it ended between the two calls
            break
        if started is None and health(base)["accepted"] > first:
            started = now[0]
        marks.append(now)
        time.sleep(period)
    out = {"tree": math.nan, "writer": math.nan, "emulator": math.nan}
    if started is None or not marks:
        return out
    end = started + 0.9 * (marks[-1][0] - started)
    mid = [m for m in marks if started + 1.0 <= m[0] <= end]
    if len(mid) < 2:
        return out
    span = mid[-1][0] - mid[0][0]
    for k, name in enumerate(("tree", "writer", "emulator"), 1):
        out[name] = (mid[-1][k] - mid[0][k]) / span
    return out


def tree_cpu(pids: list[int]) -> float:
    total = 0.0
    for p in pids:
        try:
            total += cpu_seconds(p)
        except OSError:
            pass
    return total


def cpu_ticks() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs: a shared VM's host may run others on our cores."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return fields[7], sum(fields[:8])


def udp_drops() -> int:
    """Datagrams this machine's kernel dropped for a full receive buffer (all sockets)."""
    rows = [
        r.split() for r in Path("/proc/net/snmp").read_text().splitlines() if r.startswith("Udp:")
    ]
    return int(rows[1][rows[0].index("RcvbufErrors")])


def health(base: str) -> dict:
    with urllib.request.urlopen(base + "/health", timeout=5) as r:
        return json.loads(r.read())


class Service:
    def __init__(
        self, model: str, folder: Path, key_file: Path | None = None, extra: tuple = ()
    ) -> None:
        self.udp, web = free_port(), free_port(socket.SOCK_STREAM)
        self.base = f"http://127.0.0.1:{web}"
        self.db = folder / "bench.db"
        args = [
            *CLI,
            "serve",
            "--model",
            model,
            "--db",
            str(self.db),
            "--listen",
            f"127.0.0.1:{self.udp}",
            "--http",
            f"127.0.0.1:{web}",
            "--stale-periods",
            "50",
        ]
        if key_file is not None:
            args += ["--key-file", str(key_file)]
        args += list(extra)
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 120
        while True:
            try:
                health(self.base)
                break
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit(f"service did not start: {self.proc.stderr.read()}") from None
                time.sleep(0.2)

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(60)


async def raw_ceiling(seconds: float = 3.0) -> float:
    class Count(asyncio.DatagramProtocol):
        n = 0

        def datagram_received(self, data, addr) -> None:
            Count.n += 1

    loop = asyncio.get_running_loop()
    port = free_port()
    transport, _ = await loop.create_datagram_endpoint(Count, local_addr=("127.0.0.1", port))
    datagram = proto.encode_sample(proto.Sample(1, 0, 0.0, {"wind_speed": 1.0, "theta": 0.0}))
    sender = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import socket, time, sys\n"
                "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
                f"d = bytes.fromhex('{datagram.hex()}')\n"
                f"end = time.monotonic() + {seconds}\n"
                "while time.monotonic() < end:\n"
                "    for _ in range(100):\n"
                f"        s.sendto(d, ('127.0.0.1', {port}))\n"
            ),
        ]
    )
    await asyncio.sleep(0.3)
    start_n, start = Count.n, time.monotonic()
    await asyncio.sleep(seconds - 0.6)
    rate = (Count.n - start_n) / (time.monotonic() - start)
    sender.wait()
    transport.close()
    return rate


def load_run(
    service: Service,
    folder: Path,
    cranes: int,
    seconds: float,
    first_id: int | None = None,
    plant: bool = False,
) -> dict:
    """Play ``cranes`` cranes at 100 Hz for ``seconds`` (real time) from another process
    (crane ids from `first_id`, by default new ones): paper-hazard, or with ``plant`` the
    fusion plant (noisy sensors at their own rates, moves)."""
    if plant:
        scenario = ["plant", "--duration", f"{seconds:g}"]
    else:
        toml = folder / f"hazard-{seconds:g}s.toml"
        toml.write_text(scenario_toml(load_scenario("paper-hazard").replace(duration=seconds)))
        scenario = [str(toml)]
    before = health(service.base)
    tree = descendants(service.proc.pid)
    writer = [p for p in tree if is_writer(p)]
    cpu0, tree0, t0 = cpu_seconds(service.proc.pid), tree_cpu(tree), time.monotonic()
    steal0, total0 = cpu_ticks()
    drops0 = udp_drops()
    emulator = subprocess.Popen(
        [
            *CLI,
            "emulate",
            *scenario,
            "--to",
            f"127.0.0.1:{service.udp}",
            "--cranes",
            str(cranes),
            "--crane-id",
            str(before["sessions"] * 1000 + 1 if first_id is None else first_id),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    used = sending_cpu(emulator, service.base, tree, writer)
    out, err = emulator.communicate()
    if emulator.returncode != 0:
        raise SystemExit(err)
    sent = int(out.split("sent ")[1].split()[0])
    # the plant plays whole moves: its stream may last longer than asked, and an emulator
    # that falls behind offers less than its stream's rate
    stream = re.search(r"\(([0-9.]+) s, ", out)
    took = re.search(r"datagrams in ([0-9.]+) s", out)
    if stream is None or took is None:
        raise SystemExit(f"the emulator's output is not understood: {out!r}")
    played = max(float(stream.group(1)), float(took.group(1)))
    time.sleep(0.5)
    after = health(service.base)
    # what still waits in the socket is late, not lost: read until the count settles
    for _ in range(20):
        time.sleep(0.25)
        again = health(service.base)
        if again["accepted"] == after["accepted"]:
            break
        after = again
    wall = time.monotonic() - t0
    tree1 = tree_cpu(tree)
    if "latency" not in after:  # a worker pool: the worst of its workers' quantiles
        lat = [w["latency"] for w in after.get("workers", []) if w.get("latency")]
        after["latency"] = {
            q: max((x[q] for x in lat if x[q] is not None), default=math.nan)
            for q in ("p50", "p99")
        }
    steal1, total1 = cpu_ticks()
    return {
        "cranes": cranes,
        "rate": sent / played,
        "seconds": played,
        "sent": sent,
        "lost": sent - (after["accepted"] - before["accepted"]),
        "dropped": udp_drops() - drops0,
        # the service's own count of its sockets' drops (the line above: every socket here)
        "socket_full": after.get("dropped", {}).get("socket_full", 0)
        - before.get("dropped", {}).get("socket_full", 0),
        "rejected": {
            k: v - before["rejected"].get(k, 0)
            for k, v in after["rejected"].items()
            if v != before["rejected"].get(k, 0)
        },
        "p50_ms": 1e3 * after["latency"]["p50"],
        "p99_ms": 1e3 * after["latency"]["p99"],
        "cpu": (cpu_seconds(service.proc.pid) - cpu0) / wall,
        "cpu_tree": (tree1 - tree0) / wall,
        # while the stream flows: the service's tree, its writer with all its threads (its
        # SQLite or PostgreSQL thread does the work), the load generator on the same cores
        "cpu_sending": used["tree"],
        "cpu_writer": used["writer"],
        "cpu_emulator": used["emulator"],
        "steal": (steal1 - steal0) / max(total1 - total0, 1),
    }


def fuzz(model: str, folder: Path, n_bad: int, channels: dict) -> dict:
    key = os.urandom(32)
    key_file = folder / "key"
    key_file.write_bytes(key)
    service = Service(model, folder, key_file)
    rng = np.random.default_rng(1)
    valid = list(Emulator(channels, 100.0, range(1, 6), key).datagrams(time.time()))
    good = [d for _, _, d in valid]
    bad: list[bytes] = []
    kinds: dict[str, int] = {}

    def add(kind: str, data: bytes) -> None:
        bad.append(data)
        kinds[kind] = kinds.get(kind, 0) + 1

    header = proto.HEADER_SIZE

    def malformed(i: int, sent: list[bytes]) -> None:
        g = good[int(rng.integers(len(good)))]
        k = i % 9
        if k == 0:
            add("random", rng.bytes(int(rng.integers(0, 1600))))
        elif k == 1:
            add("truncated", g[: int(rng.integers(0, len(g)))])
        elif k == 2:
            j = int(rng.integers(len(g)))
            add("bit_flip", g[:j] + bytes([g[j] ^ (1 << int(rng.integers(8)))]) + g[j + 1 :])
        elif k == 3:
            add("magic_version", b"XXXX" + g[4:] if i % 2 else g[:4] + b"\x09" + g[5:])
        elif k == 4:
            add("bad_crc", g[: header + 4] + bytes([g[header + 4] ^ 0xFF]) + g[header + 5 :])
        elif k == 5:
            add("bad_hmac", g[:-32] + rng.bytes(32))
        elif k == 6:
            add("missing_hmac", proto.encode_sample(proto.decode(g, key)))
        elif k == 7:
            s = proto.decode(g, key)
            name = list(s.values)[int(rng.integers(len(s.values)))]
            value = float("nan") if i % 2 else 1e9
            add(
                "nan_range",
                proto.encode_sample(
                    proto.Sample(s.crane_id, s.sequence, s.timestamp, {**s.values, name: value}),
                    key,
                ),
            )
        else:
            # a datagram already sent, sent again (a replay cannot come from the future)
            add("replayed", sent[int(rng.integers(len(sent)))] if sent else rng.bytes(40))

    # the valid stream keeps its order; the malformed ones fall at random places in it
    is_bad = np.zeros(len(good) + n_bad, bool)
    is_bad[rng.choice(is_bad.size, n_bad, replace=False)] = True
    stream: list[bytes] = []
    sent_good: list[bytes] = []
    goods = iter(good)
    for b in is_bad:
        if b:
            malformed(len(bad), sent_good)
            stream.append(bad[-1])
        else:
            sent_good.append(next(goods))
            stream.append(sent_good[-1])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    for j, data in enumerate(stream):
        sock.sendto(data, ("127.0.0.1", service.udp))
        if j % 50 == 49:
            time.sleep(0.005)  # about 10,000 datagrams/s
    sent_wall = time.monotonic() - t0
    time.sleep(1.0)
    h = health(service.base)
    service.stop()
    with SQLiteStore(service.db) as store:
        stored = store.count("samples")
    return {
        "valid": len(good),
        "malformed": len(bad),
        "kinds": kinds,
        "seconds": sent_wall,
        "accepted": h["accepted"],
        "stored": stored,
        "rejected": h["rejected"],
        "rejected_total": sum(h["rejected"].values()),
        "alive": service.proc.returncode == 0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="gaps")
    ap.add_argument("--cranes", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--fuzz", type=int, default=100_000)
    ap.add_argument("--ramp", default="60,70,80,100,120,150,200")
    ap.add_argument("--fusion", action="store_true", help="serve --fusion (the fusion loop)")
    ap.add_argument("--workers", type=int, default=1, help="serve --workers N")
    ap.add_argument(
        "--steering", default="kernel", help="serve --steering kernel|dispatcher (with --workers)"
    )
    ap.add_argument(
        "--plant", action="store_true", help="emulate the fusion plant, not paper-hazard"
    )
    args = ap.parse_args()
    extra = ["--workers", str(args.workers), *(["--fusion"] if args.fusion else [])]
    if args.workers != 1:
        extra += ["--steering", args.steering]
    channels = plant_channels(load_scenario("paper-hazard"))
    print(f"machine: {os.cpu_count()} cores; model {args.model}; serve {' '.join(extra)}")
    print(f"raw asyncio UDP receive ceiling: {asyncio.run(raw_ceiling()):,.0f} datagrams/s")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        service = Service(args.model, folder, extra=tuple(extra))
        try:
            r = load_run(service, folder, args.cranes, args.seconds, plant=args.plant)
            print(
                f"load: {r['cranes']} cranes at 100 Hz ({r['rate']:,.0f} datagrams/s) for "
                f"{r['seconds']:g} s: {r['lost']} of {r['sent']} lost ({r['dropped']} dropped by "
                f"the kernel for a full receive buffer, {r['socket_full']} of them at the "
                f"service's sockets), latency p50 "
                f"{r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, service CPU {r['cpu']:.0%} "
                f"(with its store writer and workers {r['cpu_tree']:.0%}; while the stream "
                f"flows {r['cpu_sending']:.0%}, of it the writer {r['cpu_writer']:.0%}, and the "
                f"emulator {r['cpu_emulator']:.0%}), rejected {r['rejected']}; CPU time stolen "
                f"by the VM's host {r['steal']:.1%}"
            )
            for cranes in (int(c) for c in args.ramp.split(",") if c):
                r = load_run(service, folder, cranes, 10.0, plant=args.plant)
                ok = r["lost"] == 0 and r["p99_ms"] <= 20.0
                print(
                    f"ramp: {cranes} cranes ({r['rate']:,.0f}/s): lost {r['lost']} (kernel drops "
                    f"{r['dropped']}, at the service's sockets {r['socket_full']}), p99 "
                    f"{r['p99_ms']:.2f} ms, CPU {r['cpu']:.0%} ({r['cpu_tree']:.0%} with its "
                    f"children; while the stream flows {r['cpu_sending']:.0%}, the writer "
                    f"{r['cpu_writer']:.0%}, the emulator {r['cpu_emulator']:.0%}), stolen "
                    f"{r['steal']:.1%} -> "
                    f"{'sustained' if ok else 'NOT sustained'}"
                )
                if not ok:
                    break
        finally:
            service.stop()
        (folder / "bench.db").unlink(missing_ok=True)
        if args.fuzz:
            f = fuzz(args.model, folder, args.fuzz, channels)
            print(
                f"fuzz: {f['malformed']:,} malformed ({f['kinds']}) among {f['valid']:,} valid "
                f"in {f['seconds']:.1f} s: service up: {f['alive']}, valid accepted "
                f"{f['accepted']:,}, stored {f['stored']:,}, rejected {f['rejected_total']:,} "
                f"by reason {f['rejected']}"
            )


if __name__ == "__main__":
    main()
