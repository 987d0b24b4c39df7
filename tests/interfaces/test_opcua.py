"""The OPC UA server with asyncua's real client: certificates, users, the crane's nodes."""

from __future__ import annotations

import asyncio
import time

import pytest
from asyncua import Client, ua
from asyncua.crypto.security_policies import (
    SecurityPolicyAes256Sha256RsaPss,
    SecurityPolicyBasic256Sha256,
)

from cranesense.interfaces.opcua import (
    NAMESPACE,
    VERDICTS,
    CraneInfo,
    OpcUaConfig,
    OpcUaServer,
)
from cranesense.interfaces.users import Users, hash_password
from tests.interfaces.conftest import crane_object, make_client_certificate

CLIENT_URI = "urn:cranesense-tests:scada"
ROBOTICS = "http://opcfoundation.org/UA/Robotics/"
CRANES = "http://opcfoundation.org/UA/CranesHoists/"
DI = "http://opcfoundation.org/UA/DI/"


def verdict(name: str, reasons=(), speed=0.5, **indicators) -> dict:
    return {
        "crane_id": 3,
        "verdict": name,
        "criteria": ["lift_off"] if name == "DANGER" else [],
        "reasons": list(reasons),
        "indicators": {"wheel_load_FL": 81_000.0, **indicators},
        "advice": {"max_speed": speed, "stop_recommended": name == "DANGER", "wind_mean": 12.0},
        "issued": time.time(),
        "data_age": 0.01,
    }


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("opcua")
    trust, other = d / "trust", d / "other"
    trust.mkdir()
    other.mkdir()
    cert, key = make_client_certificate(trust, "scada", CLIENT_URI)
    stranger = make_client_certificate(other, "stranger", CLIENT_URI)
    users = Users({"operator": hash_password("right horse battery")})
    info = CraneInfo("hydropower-150t", "150 t dam crane", 0.5, 0.4, "station-a")
    srv = OpcUaServer(
        OpcUaConfig("opc.tcp://127.0.0.1:0", users, trust, d / "pki", rate=20.0, crane=info)
    )
    asyncio.run(srv.start())
    srv.offer(3, verdict("SAFE"))
    try:
        yield srv, (cert, key), stranger
    finally:
        asyncio.run(srv.stop())


def client(url: str, cert_key, user="operator", password="right horse battery"):
    c = Client(url, timeout=10)
    c.application_uri = CLIENT_URI
    c.secure_channel_timeout = 30_000
    if user is not None:
        c.set_user(user)
        c.set_password(password)
    return c


async def secure(c: Client, cert_key, policy=SecurityPolicyBasic256Sha256) -> Client:
    cert, key = cert_key
    await c.set_security(policy, str(cert), str(key), mode=ua.MessageSecurityMode.SignAndEncrypt)
    return c


async def crane_node(c: Client, cid: int):
    ns = await c.get_namespace_index(NAMESPACE)
    return ns, await c.nodes.objects.get_child(f"{ns}:Crane {cid}")


def test_client_with_certificate_and_password_browses_reads_and_subscribes(server):
    srv, good, _ = server

    async def run():
        c = await secure(client(srv.url, good), good)
        async with c:
            ns, crane = await crane_node(c, 3)
            # one CraneMotionDeviceSystemType object per crane
            ch = await c.get_namespace_index(CRANES)
            tdef = await crane.read_type_definition()
            assert tdef == ua.NodeId(2112, ch)
            node = await crane.get_child(f"{ns}:Verdict")
            assert VERDICTS[await node.read_value()] == "SAFE"
            enum = c.get_node(await node.read_data_type())
            assert (await enum.read_browse_name()).Name == "VerdictEnum"
            changes: list = []

            class Handler:
                def datachange_notification(self, node, val, data):
                    changes.append(val)

            sub = await c.create_subscription(50, Handler())
            await sub.subscribe_data_change(node)
            reasons = await crane.get_child(f"{ns}:Reasons")
            srv.offer(3, verdict("DANGER", ["RL lifted off the rail"], speed=0.0))
            deadline = time.monotonic() + 10
            while VERDICTS.index("DANGER") not in changes and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            assert VERDICTS.index("DANGER") in changes
            assert await reasons.read_value() == ["RL lifted off the rail"]
            rob, di = await c.get_namespace_index(ROBOTICS), await c.get_namespace_index(DI)
            limit = await crane.get_child(
                [
                    f"{rob}:MotionDevices",
                    f"{ns}:Crane",
                    f"{rob}:Axes",
                    f"{ns}:Trolley",
                    f"{di}:ParameterSet",
                    f"{ch}:SpeedLimitDirPlus",
                ]
            )
            assert await limit.read_value() == 0.0
            stop = await crane.get_child(f"{ns}:StopRecommended")
            assert await stop.read_value() is True
            # the advice is read-only for clients
            with pytest.raises(ua.UaStatusCodeError):
                await limit.write_value(ua.DataValue(ua.Variant(1.0, ua.VariantType.Double)))
            await sub.delete()

    asyncio.run(run())


def test_the_newer_rsa_pss_policy_is_offered(server):
    srv, good, _ = server

    async def run():
        c = await secure(client(srv.url, good), good, SecurityPolicyAes256Sha256RsaPss)
        async with c:
            _, crane = await crane_node(c, 3)
            assert crane is not None

    asyncio.run(run())


def test_no_none_endpoint_and_no_anonymous_log_in(server):
    srv, good, _ = server

    async def run():
        endpoints = await Client(srv.url, timeout=10).connect_and_get_server_endpoints()
        modes = {e.SecurityMode for e in endpoints}
        assert modes == {ua.MessageSecurityMode.SignAndEncrypt}
        tokens = {t.TokenType for e in endpoints for t in e.UserIdentityTokens}
        assert tokens == {ua.UserTokenType.UserName}
        with pytest.raises(Exception):  # noqa: B017 (whatever the refusal, no session)
            async with client(srv.url, None, user=None):
                pass
        anonymous = await secure(client(srv.url, good, user=None), good)
        with pytest.raises(ua.UaStatusCodeError):
            async with anonymous:
                pass

    asyncio.run(run())


def test_untrusted_certificate_is_refused(server):
    srv, _, stranger = server

    async def run():
        c = await secure(client(srv.url, stranger), stranger)
        with pytest.raises(ua.UaStatusCodeError) as err:
            async with c:
                pass
        assert "Untrusted" in type(err.value).__name__ or "Untrusted" in str(err.value)

    asyncio.run(run())


def test_wrong_password_is_refused(server):
    srv, good, _ = server

    async def run():
        for user, password in (("operator", "wrong"), ("nobody", "right horse battery")):
            c = await secure(client(srv.url, good, user, password), good)
            with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                async with c:
                    pass

    asyncio.run(run())


def test_identification_and_the_gantry_axis_speed_limits(server):
    srv, good, _ = server

    async def run():
        c = await secure(client(srv.url, good), good)
        async with c:
            ns, crane = await crane_node(c, 3)
            rob, di = await c.get_namespace_index(ROBOTICS), await c.get_namespace_index(DI)
            ch = await c.get_namespace_index(CRANES)
            ident = await crane.get_child(f"{di}:Identification")

            async def read(parent, name):
                value = await (await parent.get_child(f"{di}:{name}")).read_value()
                return getattr(value, "Text", value)  # LocalizedText or String

            assert await read(ident, "Model") == "hydropower-150t"  # from the crane spec
            assert await read(ident, "ProductInstanceUri") == (
                "urn:cranesense:station-a:hydropower-150t:crane-3"
            )
            assert (await read(ident, "Manufacturer")).startswith("not given")
            assert (await read(ident, "SerialNumber")).startswith("not given")
            assert await read(ident, "AssetId") == "3"
            device = await crane.get_child([f"{rob}:MotionDevices", f"{ns}:Crane"])
            assert (await read(device, "SerialNumber")).endswith("crane id 3)")
            axes = [f"{rob}:MotionDevices", f"{ns}:Crane", f"{rob}:Axes"]

            async def param(axis, name):
                node = await crane.get_child([*axes, f"{ns}:{axis}", f"{di}:ParameterSet"])
                return await (await node.get_child(f"{ch}:{name}")).read_value()

            assert await param("Trolley", "RatedSpeed") == 0.5
            assert await param("Gantry", "RatedSpeed") == 0.4

            async def until(fn, what):
                deadline = time.monotonic() + 10
                while not await fn():
                    assert time.monotonic() < deadline, what
                    await asyncio.sleep(0.05)

            # gantry torque allowed: no gantry limit beyond its rated speed
            srv.offer(3, verdict("SAFE", speed=0.3) | {"advice": {"max_speed": 0.3,
                      "max_gantry_torque": 40_000.0, "stop_recommended": False}})  # fmt: skip
            await until(lambda: _is(param("Trolley", "SpeedLimitDirPlus"), 0.3), "trolley 0.3")
            assert await param("Gantry", "SpeedLimitDirMinus") == 0.4
            assert await param("Gantry", "SpeedLimitEnabledDirPlus") is False
            # stop recommended: both axes limited to 0
            srv.offer(3, verdict("DANGER", speed=0.0))
            await until(lambda: _is(param("Gantry", "SpeedLimitDirPlus"), 0.0), "gantry 0")
            assert await param("Gantry", "SpeedLimitEnabledDirMinus") is True
            assert await param("Trolley", "SpeedLimitDirMinus") == 0.0

    asyncio.run(run())


async def _is(read, expected) -> bool:
    return await read == expected


CORNERS = {"A1": 512_000.0, "A2": 498_000.0, "B1": 505_000.0, "B2": 490_000.0}
PORTAL = {f"gantry_load_{c}": n for c, n in CORNERS.items()} | {
    "stability_margin": 1.8,
    "gantry_lift_A1": 0.0,
}
ROUND_TRIP = 1e-6
"""A load's error through an OPC UA Double [N]: none but the float's own (1e-10 N at 5e5 N)."""


def test_corner_loads_reach_a_subscription_and_small_changes_wait_for_the_deadband(server):
    srv, good, _ = server
    deadband = srv.config.load_deadband
    assert deadband > 0.0

    async def run():
        c = await secure(client(srv.url, good), good)
        async with c:
            srv.offer(5, verdict("SAFE", **PORTAL) | {"data_age": 0.01})
            srv.offer(6, verdict("SAFE"))  # a crane without a portal
            ns = await c.get_namespace_index(NAMESPACE)
            crane = await crane_object(c, ns, 5, timeout=10)
            loads = {k: await crane.get_child(f"{ns}:CornerLoad{k}") for k in CORNERS}
            age = await crane.get_child(f"{ns}:DataAge")
            seen: dict = {}

            class Handler:
                def datachange_notification(self, node, val, data):
                    seen.setdefault(node.nodeid, []).append(val)

            sub = await c.create_subscription(20, Handler())
            await sub.subscribe_data_change([*loads.values(), age])

            async def until(fn, what):
                deadline = time.monotonic() + 10
                while not fn():
                    assert time.monotonic() < deadline, what
                    await asyncio.sleep(0.02)

            await until(lambda: len(seen) == 5, "the corner loads in the subscription")
            for name, node in loads.items():
                assert abs(seen[node.nodeid][-1] - CORNERS[name]) <= ROUND_TRIP
            margin = await (await crane.get_child(f"{ns}:StabilityMargin")).read_value()
            assert abs(margin - 1.8) <= 1e-12
            assert await (await crane.get_child(f"{ns}:CornerLiftA1")).read_value() == 0.0
            lift_b2 = await crane.get_child(f"{ns}:CornerLiftB2")  # not in the verdict
            dv = await lift_b2.read_data_value(raise_on_bad_status=False)
            assert dv.StatusCode.value == ua.StatusCodes.BadNoData

            async def offer(v: dict, data_age: float) -> list:
                # DataAge has no deadband and is written after the loads: once its change
                # has arrived, so has any load change of the same verdict
                srv.offer(5, v | {"data_age": data_age})
                await until(lambda: seen[age.nodeid][-1] == data_age, f"data age {data_age}")
                return seen[loads["A1"].nodeid]

            a1 = CORNERS["A1"]
            n = len(await offer(verdict("SAFE", **PORTAL), 0.015))
            within = PORTAL | {"gantry_load_A1": a1 + 0.5 * deadband}
            assert len(await offer(verdict("SAFE", **within), 0.02)) == n, "within the deadband"
            assert abs(await loads["A1"].read_value() - a1) <= ROUND_TRIP
            # beyond the deadband from the value last written (not from the one held back)
            beyond = PORTAL | {"gantry_load_A1": a1 + 1.5 * deadband}
            got = await offer(verdict("SAFE", **beyond), 0.03)
            assert len(got) == n + 1 and abs(got[-1] - (a1 + 1.5 * deadband)) <= ROUND_TRIP
            # a change within the deadband that comes with a verdict change is written
            tiny = PORTAL | {"gantry_load_A1": a1 + 1.6 * deadband}
            got = await offer(verdict("DANGER", ["A1 corner load alarm"], **tiny), 0.04)
            assert len(got) == n + 2 and abs(got[-1] - (a1 + 1.6 * deadband)) <= ROUND_TRIP
            # the crane without a portal: its corner values not known (bad quality, no NaN)
            other = await crane_object(c, ns, 6, timeout=10)
            node = await other.get_child(f"{ns}:CornerLoadB2")
            dv = await node.read_data_value(raise_on_bad_status=False)
            assert dv.StatusCode.value == ua.StatusCodes.BadNoData and dv.Value.Value is None
            await sub.delete()

    asyncio.run(run())
