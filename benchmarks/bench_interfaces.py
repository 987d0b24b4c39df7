"""Verdict latency of ``cranesense serve`` with OPC UA and MQTT Sparkplug B on.

K cranes at 100 Hz over loopback UDP (the emulator in its own process), the service
publishing at 10 Hz through its OPC UA server (a SCADA: an asyncua client subscribed to every
crane's ``Verdict`` and ``WheelLoadRR``) and its Sparkplug B edge node (a local mosquitto, a
paho subscriber counting the messages). The SCADA and the subscriber run in one process of
their own ("the plant"), neither in the sender's nor in the service's, so that their work is
seen, and counted, as what it is: other load on the same cores. The same run without the
interfaces comes first, on the same machine, for comparison.

Each run is one emulator stream of warm-up plus measured seconds, into a fresh service: the
warm-up makes the cranes (and their OPC UA nodes) and lets the SCADA subscribe; the measured
window starts once it has. Lost datagrams are counted over the whole stream; the latency over
the window: p99 of the service's last 100,000 verdicts, and the share of the window's
verdicts above 20 ms from the service's latency histogram (p99 <= 20 ms means a share of at
most 1%). CPU per process over the window: service, publisher processes, plant, mosquitto,
emulator; and how busy the machine's cores were.

Run: ``python benchmarks/bench_interfaces.py [--cranes 50] [--seconds 30]`` (needs mosquitto).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_service import CLI, Service, cpu_seconds, free_port, health

from cranesense.interfaces.users import add_user
from cranesense.scenario import scenario_toml
from cranesense.spec import load_scenario
from tests.interfaces.conftest import (
    MQTT_PASSWORD,
    MQTT_USER,
    Broker,
    crane_object,
    make_client_certificate,
    scada,
)

URI = "urn:cranesense-bench:scada"
WARM_UP = 90.0
"""Seconds of stream before the measured window (the SCADA subscribes meanwhile)."""


# -- the plant: SCADA and Sparkplug subscriber, in their own process --------------------------


def plant(opc: int, cert: str, key: str, cranes: int, mqtt_port: int) -> None:
    """Subscribe to every crane by OPC UA and to every Sparkplug message; print ``ready``,
    then a JSON line of counts for every line read on stdin."""
    counts = {"opcua": 0, "sparkplug": 0}
    sub = _count_sparkplug(mqtt_port, counts)
    ready = threading.Event()

    def answer() -> None:
        ready.wait()
        for _ in sys.stdin:
            print(json.dumps(counts), flush=True)
        os._exit(0)

    threading.Thread(target=answer, daemon=True).start()
    try:
        while True:
            try:
                asyncio.run(_scada(opc, Path(cert), Path(key), cranes, counts, ready))
            except (OSError, TimeoutError, ConnectionError) as exc:
                if ready.is_set():
                    raise
                print(f"SCADA: {exc!r}; connecting again", file=sys.stderr, flush=True)
    finally:
        sub.loop_stop()


async def _scada(port, cert, key, cranes, counts, ready) -> None:
    while True:  # the service answers HTTP before its OPC UA server listens
        try:
            socket.create_connection(("127.0.0.1", port), 1.0).close()
            break
        except OSError:
            await asyncio.sleep(0.2)
    url = f"opc.tcp://127.0.0.1:{port}"
    async with scada(url, cert, key, "scada", "bench password", URI, timeout=60) as (c, ns):

        class Handler:
            def datachange_notification(self, node, val, data):
                counts["opcua"] += 1

        sub = await c.create_subscription(100, Handler())
        nodes = []
        for cid in range(1, cranes + 1):
            crane = await crane_object(c, ns, cid, timeout=600)
            nodes.append(await crane.get_child(f"{ns}:Verdict"))
            nodes.append(await crane.get_child(f"{ns}:WheelLoadRR"))
            if cid % 10 == 0:
                print(f"SCADA: {cid} cranes found", file=sys.stderr, flush=True)
        await sub.subscribe_data_change(nodes)
        print("ready", flush=True)
        ready.set()
        while True:
            await asyncio.sleep(1.0)


def _count_sparkplug(port: int, counts: dict):
    import paho.mqtt.client as mqtt

    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    c.username_pw_set(MQTT_USER, MQTT_PASSWORD)

    def on_message(client, userdata, msg):
        counts["sparkplug"] += 1

    c.on_connect = lambda cl, *a: cl.subscribe("spBv1.0/#", qos=0)
    c.on_message = on_message
    c.connect("127.0.0.1", port)
    c.loop_start()
    return c


# -- measuring --------------------------------------------------------------------------------


def loadavg() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def cpu_busy() -> tuple[int, int]:
    """(busy, total) jiffies of all CPUs (busy: neither idle nor waiting for I/O)."""
    f = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    return sum(f) - f[3] - f[4], sum(f)


def over_20ms(base: str) -> tuple[int, int]:
    """(verdicts above 20 ms, all verdicts) from the service's latency histogram."""
    with urllib.request.urlopen(base + "/metrics", timeout=5) as r:
        text = r.read().decode()
    buckets = dict(
        re.findall(r'^cranesense_verdict_latency_seconds_bucket\{le="([^"]+)"\} (\S+)$', text, re.M)
    )
    within, total = float(buckets["0.02"]), float(buckets["+Inf"])
    return int(total - within), int(total)


def children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def cpu_of(pids: dict[str, list[int]]) -> dict[str, float]:
    out = {}
    for name, ps in pids.items():
        total = 0.0
        for p in ps:
            try:
                total += cpu_seconds(p)
            except OSError:
                pass
        out[name] = total
    return out


def run(
    service: Service, folder: Path, cranes: int, seconds: float, plant_args=None, profile=None
) -> dict:
    """One stream of WARM_UP + `seconds` into `service`, measured after the warm-up (and
    after the plant, if any, has subscribed)."""
    scenario = folder / f"hazard-{WARM_UP + seconds:g}s.toml"
    duration = WARM_UP + seconds
    scenario.write_text(scenario_toml(load_scenario("paper-hazard").replace(duration=duration)))
    emulator = subprocess.Popen(
        [
            *CLI,
            "emulate",
            str(scenario),
            "--to",
            f"127.0.0.1:{service.udp}",
            "--cranes",
            str(cranes),
            "--crane-id",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    while health(service.base)["accepted"] == 0:  # the emulator simulates before it sends
        if emulator.poll() is not None:
            raise SystemExit(emulator.stderr.read())
        time.sleep(0.05)
    start = time.monotonic()
    client = None
    if plant_args is not None:
        client = subprocess.Popen(
            [sys.executable, __file__, "--plant", *map(str, plant_args)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=open(folder / "plant.log", "w"),  # asyncua's chatter when the server stops
            text=True,
        )
        line = client.stdout.readline().strip()
        if line != "ready":
            raise SystemExit(f"the SCADA did not subscribe: {(folder / 'plant.log').read_text()}")
        if time.monotonic() - start > WARM_UP - 1.0:
            raise SystemExit(
                f"the SCADA took longer than the {WARM_UP:g} s warm-up to subscribe: "
                + (folder / "plant.log").read_text()[-2000:]
            )
    time.sleep(max(0.0, start + WARM_UP - time.monotonic()))

    def snapshot() -> dict:
        s = {"health": health(service.base), "over": over_20ms(service.base), "t": time.monotonic()}
        s["busy"] = cpu_busy()
        pids = {
            "service": [service.proc.pid],
            "publishers": children(service.proc.pid),
            "plant": [client.pid] if client else [],
            "mosquitto": [int(p) for p in os.environ.get("BENCH_BROKER_PID", "").split() if p],
            "emulator": [emulator.pid],
        }
        s["cpu"] = cpu_of(pids)
        if client is not None:
            client.stdin.write("\n")
            client.stdin.flush()
            s["plant"] = json.loads(client.stdout.readline())
        return s

    before = snapshot()
    spies = []
    if profile is not None:
        window = max(1, int(start + duration - 1.0 - time.monotonic()))
        for pid in [service.proc.pid, *children(service.proc.pid)]:
            raw = profile / f"py-spy-{pid}.txt"
            spies.append((pid, raw, _spy(pid, raw, window)))
    time.sleep(max(0.0, start + duration - 0.5 - time.monotonic()))
    after = snapshot()
    for pid, raw, spy in spies:
        spy.wait(60)
        print(gil_summary(pid, raw))
    out, err = emulator.communicate(timeout=120)
    if emulator.returncode != 0:
        raise SystemExit(err)
    time.sleep(0.5)
    final = health(service.base)
    if client is not None:
        client.stdin.close()
        client.wait(10)
    sent = int(out.split("sent ")[1].split()[0])
    wall = after["t"] - before["t"]
    busy = (after["busy"][0] - before["busy"][0]) / max(after["busy"][1] - before["busy"][1], 1)
    over = after["over"][0] - before["over"][0]
    judged = after["over"][1] - before["over"][1]
    r = {
        "cranes": cranes,
        "sent": sent,
        "lost": sent - final["accepted"],
        "rejected": final["rejected"],
        "rate": sent / duration,
        "p50_ms": 1e3 * after["health"]["latency"]["p50"],
        "p99_ms": 1e3 * after["health"]["latency"]["p99"],
        "over_20ms": over / max(judged, 1),
        "judged": judged,
        "window": wall,
        "cpu": {k: (after["cpu"][k] - before["cpu"][k]) / wall for k in after["cpu"]},
        # the service's own cost, which other load on the cores does not change much
        "ms_per_1000": 1e6
        * (after["cpu"]["service"] - before["cpu"]["service"])
        / max(after["health"]["accepted"] - before["health"]["accepted"], 1),
        "busy": busy,
    }
    if client is not None:
        r["plant"] = {k: after["plant"][k] - before["plant"][k] for k in after["plant"]}
        with urllib.request.urlopen(service.base + "/metrics", timeout=5) as m:
            text = m.read().decode()
        r["publishers"] = {
            k: int(float(v))
            for k, v in re.findall(
                r"^cranesense_((?:opcua|sparkplug)_\w+)_total (\S+)$", text, re.M
            )
        }
    return r


def _spy(pid: int, raw: Path, seconds: int) -> subprocess.Popen:
    """py-spy sampling the threads of `pid` that hold the GIL, for `seconds`."""
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    return subprocess.Popen(
        [
            spy,
            "record",
            "--gil",
            "--threads",
            "--nonblocking",
            "--format",
            "raw",
            "-r",
            "200",
            "-d",
            str(seconds),
            "-p",
            str(pid),
            "-o",
            str(raw),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def gil_summary(pid: int, raw: Path, top: int = 8) -> str:
    """Who held the GIL in `pid`: samples by thread, and the functions that took most."""
    threads: dict[str, int] = {}
    funcs: dict[str, int] = {}
    total = 0
    try:
        lines = raw.read_text().splitlines()
    except OSError:
        return f"  py-spy: no profile of {pid} (is py-spy installed, may it ptrace?)"
    for line in lines:
        stack, _, n = line.rpartition(" ")
        frames = stack.split(";")
        n = int(n)
        total += n
        thread = next((f for f in frames if f.startswith("thread ")), "thread ?")
        name = re.sub(r"thread \(0x[0-9A-Fa-f]+\)", "", thread).strip() or thread
        threads[name] = threads.get(name, 0) + n
        leaf = frames[-1] if frames else "?"
        funcs[leaf] = funcs.get(leaf, 0) + n
    cmd = (
        Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if Path(f"/proc/{pid}").exists()
        else []
    )
    what = "publisher" if b"cranesense.interfaces.process" in cmd else "service"
    lines = [f"  py-spy {what} {pid}: {total} samples holding the GIL (200 Hz)"]
    for name, n in sorted(threads.items(), key=lambda kv: -kv[1]):
        lines.append(f"    {name}: {n / max(total, 1):.0%}")
    for name, n in sorted(funcs.items(), key=lambda kv: -kv[1])[:top]:
        lines.append(f"    {n / max(total, 1):5.1%} {name}")
    return "\n".join(lines)


def report(name: str, r: dict) -> None:
    cpu = ", ".join(f"{k} {v:.0%}" for k, v in r["cpu"].items() if v > 0)
    print(
        f"{name}: {r['cranes']} cranes at 100 Hz ({r['rate']:,.0f} datagrams/s): {r['lost']} of "
        f"{r['sent']} lost{' (rejected ' + str(r['rejected']) + ')' if r['rejected'] else ''}; "
        f"over the last {r['window']:.0f} s: verdict latency p50 {r['p50_ms']:.2f} ms, p99 "
        f"{r['p99_ms']:.2f} ms ({'within' if r['p99_ms'] <= 20 else 'ABOVE'} 20 ms), "
        f"{r['over_20ms']:.2%} of {r['judged']:,} verdicts above 20 ms; CPU (of one core): "
        f"{cpu}; the service's CPU per 1,000 datagrams {r['ms_per_1000']:.0f} ms; cores busy "
        f"{r['busy']:.0%}; load average {loadavg()}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="gaps")
    ap.add_argument("--cranes", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--plant", nargs=5, help=argparse.SUPPRESS)
    ap.add_argument(
        "--py-spy", action="store_true", help="Sample who holds the service's GIL (py-spy)."
    )
    ap.add_argument("--skip-off", action="store_true", help="Only the run with them on.")
    ap.add_argument("--warm-up", type=float, default=WARM_UP, help="Seconds before measuring.")
    args = ap.parse_args()
    globals()["WARM_UP"] = args.warm_up
    if args.plant:
        opc, cert, key, cranes, mqtt_port = args.plant
        plant(int(opc), cert, key, int(cranes), int(mqtt_port))
        return
    if not shutil.which("mosquitto") and not Path("/usr/sbin/mosquitto").exists():
        raise SystemExit("mosquitto is not installed (apt-get install mosquitto)")
    print(f"machine: {os.cpu_count()} cores, load average {loadavg()}; model {args.model}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if not args.skip_off:
            base = Service(args.model, folder)
            try:
                report("interfaces off", run(base, folder, args.cranes, args.seconds))
            finally:
                base.stop()
        broker = Broker(folder)
        broker.start()
        os.environ["BENCH_BROKER_PID"] = str(broker.proc.pid)
        opc = free_port(socket.SOCK_STREAM)
        trust = folder / "trust"
        trust.mkdir()
        cert, key = make_client_certificate(trust, "scada", URI, folder)
        add_user(folder / "users", "scada", "bench password")
        (folder / "mqtt").write_text(f"{MQTT_USER}:{MQTT_PASSWORD}\n")
        extra = (
            "--opcua", f"opc.tcp://127.0.0.1:{opc}", "--opcua-users", str(folder / "users"),
            "--opcua-trust", str(trust), "--mqtt", broker.url,
            "--mqtt-credentials", str(folder / "mqtt"), "--mqtt-node", "bench",
            "--data-dir", str(folder / "data"), "--publish-rate", "10",
        )  # fmt: skip
        (folder / "bench.db").unlink(missing_ok=True)
        svc = Service(args.model, folder, extra=extra)
        try:
            r = run(
                svc,
                folder,
                args.cranes,
                args.seconds,
                (opc, cert, key, args.cranes, broker.port),
                folder if args.py_spy else None,
            )
            report("OPC UA + Sparkplug on", r)
            print(
                f"  OPC UA: {r['plant']['opcua']:,} data-change notifications in the window to "
                f"one client subscribed to {2 * args.cranes} variables; Sparkplug: "
                f"{r['plant']['sparkplug']:,} messages to one subscriber; the publishers' "
                f"counts over the run: {r['publishers']}"
            )
        finally:
            svc.stop()
            broker.kill()


if __name__ == "__main__":
    main()
