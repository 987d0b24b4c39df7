"""``cranesense serve --opcua ... --mqtt ...`` as a real process: storm-gust turns the crane
DANGER in an OPC UA subscription and in Sparkplug DDATA, through a broker restart, and the
NDEATH Will reaches a subscriber when the service is killed with -9."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import socket
import subprocess
import time
import urllib.request

from cranesense.interfaces.opcua import VERDICTS
from cranesense.interfaces.sparkplug import METRICS, _alias
from cranesense.safety import storm
from cranesense.spec import CORNERS, load_crane
from tests.cli.test_serve import CLI, free_port
from tests.interfaces.conftest import (
    MQTT_PASSWORD,
    MQTT_USER,
    crane_object,
    make_client_certificate,
    metric_values,
    scada,
)

TOKEN = "t0ken-for-the-tests-0123456789"
URI = "urn:cranesense-tests:plc"
ROCKING = 0.10
"""How far the corner loads' sum strays from the crane's weight in storm-gust: the portal
rocks and sways after the trolley's buffer impacts (the sum is the weight at rest, and on
average; a unit or channel mix-up is off by far more)."""


def get(url: str, token: str | None = TOKEN) -> str:
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"} if token else {})
    with urllib.request.urlopen(req, timeout=5) as r:
        return r.read().decode()


def wait_up(url: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"service exited: {proc.stderr.read()}")
        try:
            get(url)
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError("service did not come up")


def counter(text: str, name: str) -> float:
    return float(re.search(rf"^{name} (\S+)$", text, re.M).group(1))


def test_storm_gust_reaches_opcua_and_sparkplug_through_a_broker_restart(
    broker, subscriber, tmp_path
):
    trust = tmp_path / "trust"
    trust.mkdir()
    cert, key = make_client_certificate(trust, "plc", URI, tmp_path)
    users = tmp_path / "users"
    added = subprocess.run(
        [*CLI, "users", "add", "plc", "--file", str(users)],
        input="plc password 1\n",
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert added.returncode == 0, added.stderr
    assert "plc password" not in users.read_text()
    (tmp_path / "mqtt").write_text(f"{MQTT_USER}:{MQTT_PASSWORD}\n")
    (tmp_path / "tokens").write_text(TOKEN + "\n")
    udp, web, opc = free_port(), free_port(socket.SOCK_STREAM), free_port(socket.SOCK_STREAM)
    serve = subprocess.Popen(
        [
            *CLI, "serve", "--model", "gaps", "--db", str(tmp_path / "s.db"),
            "--listen", f"127.0.0.1:{udp}", "--http", f"127.0.0.1:{web}",
            "--stale-periods", "30", "--http-tokens", str(tmp_path / "tokens"),
            "--opcua", f"opc.tcp://127.0.0.1:{opc}", "--opcua-users", str(users),
            "--opcua-trust", str(trust), "--mqtt", broker.url,
            "--mqtt-credentials", str(tmp_path / "mqtt"), "--mqtt-group", "cranesense",
            "--mqtt-node", "it-node", "--data-dir", str(tmp_path / "data"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    base = f"http://127.0.0.1:{web}"
    emulator = None
    try:
        wait_up(base + "/health", serve)
        try:
            get(base + "/cranes", token=None)
            raise AssertionError("the API answered without a token")
        except urllib.error.HTTPError as exc:
            assert exc.code == 401
        subscriber.wait(lambda: subscriber.of("NBIRTH"), 20, "NBIRTH")
        emulator = subprocess.Popen(
            [*CLI, "emulate", "storm-gust", "--to", f"127.0.0.1:{udp}"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        seen = asyncio.run(_opcua_until_danger(opc, cert, key, broker, subscriber))
        verdicts, speed, limit, reasons, corners = seen
        assert "DANGER" in verdicts
        assert any("lift" in r for r in reasons), reasons
        assert speed == limit  # the advice, where an OPC 40020 PLC reads its speed limit
        # the portal's corner loads, as judged: together they carry the crane with its 20 t
        # gate and lifting beam (within 1%: the swinging gate and the portal's sway move a
        # little load up and down; the datagram's float32 adds 1e-7)
        crane = load_crane("hydropower-150t")
        weight = storm.gantry_weight(crane, 20_000.0 + crane.hoist.lifting_beam_mass)
        assert abs(sum(corners) - weight) <= ROCKING * weight, (corners, weight)
        emulator.wait(60)
        # Sparkplug: DANGER with the lift-off reason, live or kept while the broker was away
        names = {_alias(1, k): m[0] for k, m in enumerate(METRICS)}

        def danger():
            # the crane's state as a host builds it: DBIRTH, then each DDATA's changes
            state: dict = {}
            for t, p in subscriber.messages:
                if t.endswith("/crane-1") and ("/DBIRTH/" in t or "/DDATA/" in t):
                    state.update(metric_values(p, names))
                    if state.get("verdict") == "DANGER" and "lift" in state.get("reasons", ""):
                        return dict(state)
            return None

        v = subscriber.wait(danger, 30, "DANGER with the lift-off reason in Sparkplug")
        assert "lift" in v["reasons"] and "lift_off" in v["criteria"]
        sparkplug_corners = [v[f"corner_load/{k}"] for k in CORNERS]
        assert abs(sum(sparkplug_corners) - weight) <= ROCKING * weight, sparkplug_corners
        # after the restart: NBIRTH, the DBIRTH, then the kept changes (historical), all of
        # them: the buffer held the whole outage
        topics = [t for t, _ in subscriber.messages]
        second = [i for i, t in enumerate(topics) if "/NBIRTH/" in t][1]
        after = subscriber.messages[second:]
        historical = [
            i for i, (t, p) in enumerate(after) if "DDATA" in t and p.metrics[0].is_historical
        ]
        assert historical, "nothing was kept while the broker was away"
        assert "/DBIRTH/" in after[1][0] and historical[0] == 2
        metrics = get(base + "/metrics")
        assert len(historical) == counter(metrics, "cranesense_sparkplug_buffered_total") > 0
        assert counter(metrics, "cranesense_sparkplug_dropped_total") == 0
        bdseq = metric_values(after[0][1], {})["bdSeq"]
        first = metric_values(subscriber.of("NBIRTH")[0][1], {})["bdSeq"]
        assert first == 0 and bdseq > first  # one up per CONNECT, the failed tries too
        # the publishers run in processes of their own, which must not outlive the service
        children = _children(serve.pid)
        assert len(children) == 2, children
        assert counter(metrics, "cranesense_opcua_writes_total") > 0  # counts from a child
        os.kill(serve.pid, signal.SIGKILL)
        serve.wait(10)
        death = subscriber.wait(lambda: subscriber.of("NDEATH"), 30, "NDEATH (the Will)")
        assert metric_values(death[-1][1], {})["bdSeq"] == bdseq
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in children) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in children), "a publisher outlived the service"
    finally:
        for p in (emulator, serve):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)


def _children(pid: int) -> list[int]:
    """The service's publisher processes."""
    text = open(f"/proc/{pid}/task/{pid}/children").read()
    kids = [int(c) for c in text.split()]
    return [k for k in kids if b"cranesense.interfaces.process" in _cmdline(k)]


def _cmdline(pid: int) -> bytes:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read()
    except FileNotFoundError:
        return b""


def _alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"  # a zombie has exited (its parent, killed, cannot reap it)


async def _opcua_until_danger(port, cert, key, broker, subscriber):
    """Subscribe to crane 1's Verdict; kill the broker 2 s into the storm, restart it 4 s
    later (the service's next try is later still, so the subscriber is back first)."""
    url = f"opc.tcp://127.0.0.1:{port}"
    async with scada(url, cert, key, "plc", "plc password 1", URI) as (c, ns):
        crane = await crane_object(c, ns, 1)
        verdicts: list[str] = []

        class Handler:
            def datachange_notification(self, node, val, data):
                verdicts.append(VERDICTS[val])

        sub = await c.create_subscription(50, Handler())
        await sub.subscribe_data_change(await crane.get_child(f"{ns}:Verdict"))
        await asyncio.sleep(2.0)
        broker.kill()
        await asyncio.sleep(4.0)
        broker.start()
        deadline = time.monotonic() + 60
        while "DANGER" not in verdicts and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        reasons = await (await crane.get_child(f"{ns}:Reasons")).read_value()
        speed = await (await crane.get_child(f"{ns}:MaxSpeed")).read_value()
        corners = [
            await (await crane.get_child(f"{ns}:CornerLoad{k}")).read_value() for k in CORNERS
        ]
        rob = await c.get_namespace_index("http://opcfoundation.org/UA/Robotics/")
        di = await c.get_namespace_index("http://opcfoundation.org/UA/DI/")
        ch = await c.get_namespace_index("http://opcfoundation.org/UA/CranesHoists/")
        path = [f"{rob}:MotionDevices", f"{ns}:Crane", f"{rob}:Axes", f"{ns}:Trolley"]
        limit_node = await crane.get_child([*path, f"{di}:ParameterSet", f"{ch}:SpeedLimitDirPlus"])
        limit = await limit_node.read_value()
        await sub.delete()
        return verdicts, speed, limit, reasons, corners
