"""Publishers in a process of their own: the packed verdict, a full socket, start-up errors
that come back as one line, counts back to the service, a clean stop."""

from __future__ import annotations

import asyncio
import math
import pickle
import socket
import time
from typing import ClassVar

import pytest

from cranesense.interfaces import PublisherError
from cranesense.interfaces.opcua import VERDICTS, OpcUaConfig, OpcUaServer
from cranesense.interfaces.process import PublisherProcess, pack, unpack
from cranesense.interfaces.sparkplug import SparkplugConfig, SparkplugNode
from cranesense.interfaces.users import Users, hash_password
from tests.cli.test_serve import free_port
from tests.interfaces.conftest import MQTT_USER, crane_object, make_client_certificate, scada

URI = "urn:cranesense-tests:process"


def verdict(name: str, load: float = 80_000.0, **advice) -> dict:
    return {
        "crane_id": 2,
        "verdict": name,
        "criteria": ["lift_off"] if name == "DANGER" else [],
        "reasons": ["RL lifted off the rail"] if name == "DANGER" else [],
        "indicators": {"wheel_load_RL": load, "lateral_offset": float("nan")},
        "advice": {"max_speed": 0.5, "stop_recommended": False, **advice},
        "issued": time.time(),
        "data_age": 0.01,
        "storm": {"not": "published"},
    }


def test_pack_keeps_what_the_publishers_read():
    v = verdict("DANGER", 0.0, wind_gust=21.5)
    back = unpack(pickle.loads(pickle.dumps(pack(v))))
    assert back["verdict"] == "DANGER" and back["reasons"] == v["reasons"]
    assert back["criteria"] == ["lift_off"] and back["issued"] == v["issued"]
    assert back["indicators"] == {"wheel_load_RL": 0.0}  # NaN: no value, as None reads
    assert back["advice"]["wind_gust"] == 21.5 and back["advice"]["max_speed"] == 0.5
    assert back["advice"]["max_trolley_torque"] is None
    assert "storm" not in back
    assert unpack(pack({**v, "advice": None}))["advice"] is None
    # the portal's values travel too; NaN (a crane without a portal) reads as no value
    portal = {"gantry_load_A1": 512_000.0, "gantry_lift_B2": 0.003, "stability_margin": math.nan}
    back = unpack(pack({**v, "indicators": {**v["indicators"], **portal}}))["indicators"]
    assert set(back) == {"wheel_load_RL", "gantry_load_A1", "gantry_lift_B2"}
    assert abs(back["gantry_load_A1"] - 512_000.0) <= 1e-9  # N; a float passed on as it is
    assert abs(back["gantry_lift_B2"] - 0.003) <= 1e-15  # m


class _Template:
    name = "fake"
    counts: ClassVar[dict] = {"writes": 0}

    class config:
        rate = 10.0


def test_a_full_socket_drops_and_counts_the_batch_and_keeps_the_danger():
    async def run():
        sink = PublisherProcess(_Template())
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        ours.setblocking(False)
        sink._sock = ours
        try:
            for k in range(200):  # nobody reads `theirs`: the socket fills
                for cid in range(1, 41):
                    sink.offer(cid, verdict("SAFE", 80_000.0 + k))
                sink._tick()
            assert sink.counts["pipe_dropped"] > 0 and sink.counts["pipe_sent"] > 0
            sink.offer(7, verdict("DANGER", 0.0))
            sink._tick()  # dropped too: the DANGER waits for the next send ...
            sink.offer(7, verdict("SAFE", 80_000.0))  # ... and a SAFE does not replace it
            assert sink.pending.take()[7]["verdict"] == "DANGER"
            # what did go out is whole batches of the latest verdicts
            got = pickle.loads(theirs.recv(1 << 16))
            assert got[0] == "batch" and {cid for cid, _ in got[1]} == set(range(1, 41))
        finally:
            sink._timer.cancel()
            ours.close()
            theirs.close()

    asyncio.run(run())


def test_an_unchanged_verdict_is_not_sent_again():
    async def run():
        sink = PublisherProcess(_Template())
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        ours.setblocking(False)
        theirs.setblocking(False)
        sink._sock = ours
        try:
            v = verdict("SAFE")
            sink.offer(1, v)
            sink._tick()
            sink.offer(1, {**v, "issued": v["issued"] + 0.1})  # only the time moved
            sink._tick()
            sink.offer(1, verdict("SAFE", 80_500.0))
            sink._tick()
            loads = []
            while True:
                try:
                    _, batch = pickle.loads(theirs.recv(1 << 16))
                except BlockingIOError:
                    break
                loads += [unpack(p)["indicators"]["wheel_load_RL"] for _, p in batch]
            assert loads == [80_000.0, 80_500.0]
        finally:
            sink._timer.cancel()
            ours.close()
            theirs.close()

    asyncio.run(run())


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("proc")
    trust = d / "trust"
    trust.mkdir()
    cert, key = make_client_certificate(trust, "scada", URI, d)
    return d, trust, (cert, key)


def _server(d, trust, url: str, **kw) -> PublisherProcess:
    users = Users({"operator": hash_password("pw in the child")})
    return PublisherProcess(OpcUaServer(OpcUaConfig(url, users, trust, d / "pki", rate=20.0, **kw)))


def test_opcua_in_a_child_serves_clients_and_reports_its_counts(certs):
    d, trust, (cert, key) = certs
    sink = _server(d, trust, "opc.tcp://127.0.0.1:0")

    async def run():
        await sink.start()
        try:
            assert sink.url.startswith("opc.tcp://127.0.0.1:") and not sink.url.endswith(":0")
            assert sink.proc.poll() is None
            sink.offer(2, verdict("SAFE"))
            async with scada(sink.url, cert, key, "operator", "pw in the child", URI) as (c, ns):
                crane = await crane_object(c, ns, 2)
                deadline = time.monotonic() + 30
                node = await crane.get_child(f"{ns}:Verdict")
                sink.offer(2, verdict("DANGER", 0.0))
                while VERDICTS[await node.read_value()] != "DANGER":
                    assert time.monotonic() < deadline, "DANGER never arrived"
                    await asyncio.sleep(0.05)
            while sink.counts["writes"] == 0:  # the child's counts, sent back
                assert time.monotonic() < deadline, "no counts came back"
                await asyncio.sleep(0.05)
            assert sink.counts["pipe_sent"] >= 2 and sink.counts["pipe_dropped"] == 0
        finally:
            await sink.stop()
        assert sink.proc.returncode == 0  # a clean stop, not a kill

    asyncio.run(run())


def test_a_port_in_use_comes_back_as_one_line(certs):
    d, trust, _ = certs
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    sink = _server(d, trust, f"opc.tcp://127.0.0.1:{port}")
    try:
        with pytest.raises(PublisherError) as err:
            asyncio.run(sink.start())
    finally:
        taken.close()
    text = str(err.value)
    assert text.startswith(f"--opcua opc.tcp://127.0.0.1:{port}:") and "\n" not in text
    assert sink.proc.poll() is not None  # the child has ended


def test_a_bad_server_certificate_comes_back_as_one_line(certs):
    d, trust, _ = certs
    bad = d / "bad-cert.pem"
    bad.write_text("-----BEGIN CERTIFICATE-----\nnot a certificate\n-----END CERTIFICATE-----\n")
    key = d / "bad-key.pem"
    key.write_text("not a key\n")
    sink = _server(
        d, trust, f"opc.tcp://127.0.0.1:{free_port(socket.SOCK_STREAM)}", certificate=bad,
        private_key=key,
    )  # fmt: skip
    with pytest.raises(PublisherError) as err:
        asyncio.run(sink.start())
    assert str(err.value).startswith(f"--opcua-cert {bad}: ") and "\n" not in str(err.value)


def test_a_refused_broker_log_in_comes_back_as_one_line(broker, tmp_path):
    cfg = SparkplugConfig(broker.url, MQTT_USER, "not the password", "plant", "e1", tmp_path)
    sink = PublisherProcess(SparkplugNode(cfg))
    with pytest.raises(PublisherError) as err:
        asyncio.run(sink.start())
    text = str(err.value)
    assert text.startswith(f"--mqtt {broker.url}: the broker refused") and "\n" not in text


def test_an_unreachable_broker_is_no_start_up_error(tmp_path):
    url = f"mqtt://127.0.0.1:{free_port(socket.SOCK_STREAM)}"  # nobody listens
    sink = PublisherProcess(SparkplugNode(SparkplugConfig(url, None, None, "p", "e1", tmp_path)))

    async def run():
        await sink.start()
        sink.offer(1, verdict("SAFE"))
        await asyncio.sleep(1.0)
        await sink.stop()

    asyncio.run(run())
    assert sink.proc.returncode == 0 and sink.counts["buffered"] >= 1
