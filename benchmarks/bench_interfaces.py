"""Verdict latency of ``cranesense serve`` with OPC UA and MQTT Sparkplug B on.

K cranes at 100 Hz over loopback UDP (as ``bench_service.py``), the service publishing at
10 Hz through its OPC UA server (an asyncua client subscribed to every crane's ``Verdict``)
and its Sparkplug B edge node (a local mosquitto, a paho subscriber counting the messages).
The same run without the interfaces comes first, on the same machine, for comparison.

Run: ``python benchmarks/bench_interfaces.py [--cranes 50] [--seconds 30]`` (needs mosquitto).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import socket
import sys
import tempfile
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_service import Service, free_port, load_run

from cranesense.interfaces.users import add_user
from tests.interfaces.conftest import (
    MQTT_PASSWORD,
    MQTT_USER,
    Broker,
    make_client_certificate,
)

URI = "urn:cranesense-bench:scada"


class Scada:
    """An asyncua client subscribed to every crane's Verdict, in its own thread."""

    def __init__(self, port: int, cert: Path, key: Path, cranes: list[int]) -> None:
        self.notifications = 0
        self.ready = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(
            target=lambda: asyncio.run(self._run(port, cert, key, cranes)), daemon=True
        )
        self.thread.start()

    async def _run(self, port, cert, key, cranes) -> None:
        from asyncua import Client, ua
        from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

        from cranesense.interfaces.opcua import NAMESPACE

        c = Client(f"opc.tcp://127.0.0.1:{port}", timeout=60)
        c.application_uri = URI
        c.set_user("scada")
        c.set_password("bench password")
        await c.set_security(
            SecurityPolicyBasic256Sha256,
            str(cert),
            str(key),
            mode=ua.MessageSecurityMode.SignAndEncrypt,
        )
        async with c:
            ns = await c.get_namespace_index(NAMESPACE)
            outer = self

            class Handler:
                def datachange_notification(self, node, val, data):
                    outer.notifications += 1

            sub = await c.create_subscription(100, Handler())
            nodes = []
            for cid in cranes:
                while True:
                    try:
                        crane = await c.nodes.objects.get_child(f"{ns}:Crane {cid}")
                        nodes.append(await crane.get_child(f"{ns}:Verdict"))
                        nodes.append(await crane.get_child(f"{ns}:WheelLoadRR"))
                        break
                    except ua.UaStatusCodeError:
                        await asyncio.sleep(0.2)
            await sub.subscribe_data_change(nodes)
            self.ready.set()
            while not self.stop.is_set():
                await asyncio.sleep(0.2)


def loadavg() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def report(name: str, r: dict) -> None:
    print(
        f"{name}: {r['cranes']} cranes at 100 Hz ({r['rate']:,.0f} datagrams/s): {r['lost']} of "
        f"{r['sent']} lost, verdict latency p50 {r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms "
        f"({'within' if r['p99_ms'] <= 20 else 'ABOVE'} 20 ms), service CPU {r['cpu']:.0%}, "
        f"stolen by the VM's host {r['steal']:.1%}, load average {loadavg()}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="gaps")
    ap.add_argument("--cranes", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    if not shutil.which("mosquitto") and not Path("/usr/sbin/mosquitto").exists():
        raise SystemExit("mosquitto is not installed (apt-get install mosquitto)")
    print(f"machine: {os.cpu_count()} cores, load average {loadavg()}; model {args.model}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        base = Service(args.model, folder)
        try:
            report("interfaces off", load_run(base, folder, args.cranes, args.seconds))
        finally:
            base.stop()
        broker = Broker(folder)
        broker.start()
        sub = _count_sparkplug(broker.port)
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
            # a first short pass makes every crane's nodes; the SCADA then subscribes to them
            load_run(svc, folder, args.cranes, 3.0, first_id=1)
            scada = Scada(opc, cert, key, list(range(1, args.cranes + 1)))
            if not scada.ready.wait(120):
                raise SystemExit("the OPC UA client did not subscribe")
            n0, m0 = scada.notifications, sub.n
            r = load_run(svc, folder, args.cranes, args.seconds, first_id=1)
            report("OPC UA + Sparkplug on", r)
            print(
                f"  OPC UA: {scada.notifications - n0:,} data-change notifications to one "
                f"client subscribed to {2 * args.cranes} variables; Sparkplug: "
                f"{sub.n - m0:,} messages to one subscriber"
            )
            scada.stop.set()
        finally:
            svc.stop()
            sub.loop_stop()
            broker.kill()


def _count_sparkplug(port: int):
    import paho.mqtt.client as mqtt

    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    c.n = 0  # type: ignore[attr-defined]
    c.username_pw_set(MQTT_USER, MQTT_PASSWORD)

    def on_message(client, userdata, msg):
        client.n += 1

    c.on_connect = lambda cl, *a: cl.subscribe("spBv1.0/#", qos=0)
    c.on_message = on_message
    c.connect("127.0.0.1", port)
    c.loop_start()
    return c


if __name__ == "__main__":
    main()
