"""The Sparkplug B edge node against a real mosquitto, read by a real paho subscriber."""

from __future__ import annotations

import asyncio
import time

import paho.mqtt.client as mqtt

from cranesense.interfaces.sparkplug import METRICS, SparkplugConfig, SparkplugNode, _alias
from tests.interfaces.conftest import MQTT_PASSWORD, MQTT_USER, metric_values

CORNERS = {
    "gantry_load_A1": 512_000.0,
    "gantry_load_A2": 0.0,
    "gantry_load_B1": 505_000.0,
    "gantry_load_B2": 490_000.0,
    "gantry_lift_A2": 0.004,
    "stability_margin": 0.95,
}
"""A portal's values as the service's verdict has them (A2 lifted off by 4 mm)."""


def verdict(name: str, load: float = 80_000.0, reasons=(), portal: dict | None = None) -> dict:
    return {
        "crane_id": 1,
        "verdict": name,
        "criteria": ["lift_off"] if name == "DANGER" else [],
        "reasons": list(reasons),
        "indicators": {} if name == "UNKNOWN" else {"wheel_load_RL": load, **(portal or {})},
        "advice": {"max_speed": 0.5, "stop_recommended": False, "wind_mean": 10.0},
        "issued": time.time(),
    }


def node(broker, tmp_path, **kw) -> SparkplugNode:
    cfg = SparkplugConfig(
        broker.url, MQTT_USER, MQTT_PASSWORD, "plant", "edge-1", tmp_path / "state", **kw
    )
    n = SparkplugNode(cfg)
    asyncio.run(n.start())
    return n


def names(cid: int) -> dict[int, str]:
    return {_alias(cid, k): m[0] for k, m in enumerate(METRICS)}


def command(port: int, payload: bytes) -> None:
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    c.username_pw_set(MQTT_USER, MQTT_PASSWORD)
    c.connect("127.0.0.1", port)
    c.loop_start()
    c.publish("spBv1.0/plant/NCMD/edge-1", payload, qos=1).wait_for_publish(5)
    c.loop_stop()
    c.disconnect()


def test_births_data_on_change_death_seq_and_rebirth(
    broker, subscriber, tmp_path, sparkplug_payload
):
    n = node(broker, tmp_path)
    try:
        birth = subscriber.wait(lambda: subscriber.of("NBIRTH"), 10, "NBIRTH")[0][1]
        m = metric_values(birth, {})
        assert birth.seq == 0 and m["bdSeq"] == 0 and m["Node Control/Rebirth"] is False
        n.offer(1, verdict("SAFE"))
        dbirth = subscriber.wait(lambda: subscriber.of("DBIRTH", "crane-1"), 10, "DBIRTH")[0][1]
        assert {x.name for x in dbirth.metrics} == {name for name, *_ in METRICS}
        assert len({x.alias for x in dbirth.metrics}) == len(METRICS)
        born = metric_values(dbirth, {})
        # a verdict without the portal's values: the metrics are born null
        assert born["corner_load/A1"] is None and born["stability_margin"] is None
        units = {
            x.name: x.properties.values[0].string_value for x in dbirth.metrics if x.properties.keys
        }
        assert units["corner_load/B2"] == "N" and units["corner_lift/A1"] == "m"
        n.offer(1, verdict("SAFE"))  # nothing changed: no DDATA
        n.offer(1, verdict("DANGER", 0.0, ["RL lifted off"], CORNERS))
        ddata = subscriber.wait(lambda: subscriber.of("DDATA", "crane-1"), 10, "DDATA")
        values = metric_values(ddata[0][1], names(1))
        assert values["verdict"] == "DANGER" and values["reasons"] == "RL lifted off"
        assert values["wheel_load/RL"] == 0.0 and "advice/max_speed" not in values
        for corner in ("A1", "A2", "B1", "B2"):  # a double's round trip: exact to 1e-9 N
            assert abs(values[f"corner_load/{corner}"] - CORNERS[f"gantry_load_{corner}"]) <= 1e-9
        assert abs(values["corner_lift/A2"] - 0.004) <= 1e-15
        assert abs(values["stability_margin"] - 0.95) <= 1e-15
        assert "corner_lift/A1" not in values  # still not known: unchanged, not sent
        n.offer(1, verdict("UNKNOWN", reasons=["no valid sample"]))
        subscriber.wait(lambda: subscriber.of("DDEATH", "crane-1"), 10, "DDEATH")
        seqs = [p.seq for t, p in subscriber.messages if "NDEATH" not in t and "NCMD" not in t]
        assert seqs == list(range(len(seqs)))  # 0, 1, 2, ... from the NBIRTH
        # a malformed command is ignored, a rebirth request answered
        command(broker.port, b"\xff\xff\x00garbage")
        request = sparkplug_payload()
        r = request.metrics.add(name="Node Control/Rebirth", datatype=11)
        r.boolean_value = True
        command(broker.port, request.SerializeToString())
        subscriber.wait(lambda: len(subscriber.of("NBIRTH")) == 2, 10, "the rebirth")
        assert n.counts["bad_commands"] == 1 and n.counts["rebirths"] == 1
        assert subscriber.of("NBIRTH")[1][1].seq == 0
        # the dead crane is born again for the rebirth, and dies again at once
        subscriber.wait(lambda: len(subscriber.of("DDEATH", "crane-1")) == 2, 10, "DDEATH")
        n.offer(1, verdict("SAFE"))
        subscriber.wait(lambda: len(subscriber.of("DBIRTH", "crane-1")) == 3, 10, "DBIRTH")
    finally:
        asyncio.run(n.stop())
    death = subscriber.wait(lambda: subscriber.of("NDEATH"), 10, "NDEATH")[0][1]
    assert metric_values(death, {})["bdSeq"] == 0


def test_bdseq_goes_on_across_restarts(broker, subscriber, tmp_path):
    for expected in (0, 1, 2):
        n = node(broker, tmp_path)
        try:
            subscriber.wait(lambda e=expected: len(subscriber.of("NBIRTH")) == e + 1, 10, "NBIRTH")
        finally:
            asyncio.run(n.stop())
        assert metric_values(subscriber.of("NBIRTH")[-1][1], {})["bdSeq"] == expected


def test_buffer_while_broker_away_is_bounded_and_sent_after_the_rebirth(
    broker, subscriber, tmp_path
):
    n = node(broker, tmp_path, buffer=5)
    try:
        n.offer(1, verdict("SAFE"))
        subscriber.wait(lambda: subscriber.of("DBIRTH"), 10, "DBIRTH")
        broker.kill()
        assert n.connected.wait(0) is False or _wait_down(n)
        for k in range(8):  # 8 changes, 5 kept
            n.offer(1, verdict("SAFE", 80_001.0 + k))
            time.sleep(0.25)
        assert n.counts["dropped"] == 3
        broker.start()
        subscriber.wait(lambda: len(subscriber.of("NBIRTH")) == 2, 30, "the new NBIRTH")
        subscriber.wait(
            lambda: len([1 for _, p in subscriber.of("DDATA") if p.metrics[0].is_historical]) == 5,
            10,
            "5 historical DDATA",
        )
    finally:
        asyncio.run(n.stop())
    after = subscriber.messages[
        [t for t, _ in subscriber.messages].index(subscriber.of("NBIRTH")[1][0], 1) :
    ]
    kinds = [t.split("/")[2] for t, _ in after]
    # NBIRTH, then DBIRTH, then the kept changes, oldest first
    assert kinds[:7] == ["NBIRTH", "DBIRTH", *["DDATA"] * 5], kinds
    loads = [metric_values(p, names(1))["wheel_load/RL"] for t, p in after[2:7]]
    assert loads == [80_004.0, 80_005.0, 80_006.0, 80_007.0, 80_008.0]


def _wait_down(n: SparkplugNode) -> bool:
    deadline = time.monotonic() + 10
    while n.connected.is_set() and time.monotonic() < deadline:
        time.sleep(0.02)
    return not n.connected.is_set()


def test_after_a_reconnect_no_crane_has_data_before_its_birth(broker, subscriber, tmp_path):
    # verdicts keep changing through a broker restart, and the node ticks every millisecond:
    # after the new NBIRTH each crane's DBIRTH must come before any DDATA of it (a host
    # cannot read aliases it has not been given; Sparkplug B 3.0, "Device Birth")
    cranes = range(1, 21)
    cfg = SparkplugConfig(
        broker.url, MQTT_USER, MQTT_PASSWORD, "plant", "edge-1", tmp_path / "state", rate=1000.0
    )
    n = SparkplugNode(cfg)
    publish = n._publish

    async def waiting_publish(client, topic, payload):
        # as aiomqtt does when the packet cannot go out at once: the loop runs meanwhile
        await asyncio.sleep(0.002)
        await publish(client, topic, payload)

    n._publish = waiting_publish
    asyncio.run(n.start())
    try:
        for cid in cranes:
            n.offer(cid, {**verdict("SAFE"), "crane_id": cid})
        subscriber.wait(lambda: len(subscriber.of("DBIRTH")) == len(cranes), 10, "DBIRTHs")
        broker.kill()
        _wait_down(n)
        broker.start()
        deadline = time.monotonic() + 30
        k = 0
        while len(subscriber.of("NBIRTH")) < 2 or k < 400:
            assert time.monotonic() < deadline, "no second NBIRTH"
            k += 1
            for cid in cranes:
                n.offer(cid, {**verdict("SAFE", 80_000.0 + k), "crane_id": cid})
            time.sleep(0.005)
    finally:
        asyncio.run(n.stop())
    topics = [t for t, _ in subscriber.messages]
    second = [i for i, t in enumerate(topics) if "/NBIRTH/" in t][1]
    born: set[str] = set()
    for t in topics[second:]:
        kind, device = t.split("/")[2], t.split("/")[-1]
        if kind == "DBIRTH":
            born.add(device)
        elif kind == "DDATA":
            assert device in born, f"{device}: DDATA before its DBIRTH"
    assert len(born) == len(cranes)
