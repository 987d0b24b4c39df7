"""The OPC UA server: every crane on the OPC 40020 Cranes & Hoists model, with its verdict.

The official NodeSets (DI, Machinery, Robotics, CranesHoists; package data with their MIT
licence headers) are imported in that order. Each crane is a ``CraneMotionDeviceSystemType``
object ``Crane <id>`` under Objects, with a ``CraneMotionDeviceType`` holding the trolley and
gantry travel axes (``CraneAxisType``); what OPC 40020 lacks (the verdict, its reasons, the
wheel loads, wind, offsets and the advice) sits on the same object in the cranesense
namespace, with the portal's corner loads, corner lift and stability margin where the verdict has
them. The advised largest trolley speed is also written to the trolley axis' speed-limit
variables; the advice has no gantry speed, so the gantry axis' limits are 0 where the advice
lets the gantry not move (stop recommended, or no gantry torque holds) and its rated speed,
not enabled, otherwise. Each crane's Identification carries the crane spec's model and
description, a ProductInstanceUri made from the station and the crane id, and marked
``not given`` values where the spec has none (:meth:`CraneInfo.identification`). The browse
tree is in docs/interfaces.md.

Secure by default: only Sign&Encrypt endpoints (Basic256Sha256, Aes128-Sha256-RsaOaep,
Aes256-Sha256-RsaPss), client certificates checked against a trust folder, user names with
passwords checked against a users file (:mod:`cranesense.interfaces.users`), anonymous
refused. A ``None`` endpoint exists only with ``insecure=True``, which is logged.

The server runs in its own thread and event loop; :meth:`OpcUaServer.offer` only notes the
verdict, and the thread writes the noted verdicts ``rate`` times a second on the server's fast
path (``write_attribute_value``), each value only when it changed: a load [N] only when it
moved more than :attr:`OpcUaConfig.load_deadband` from the value last written, unless the
verdict or its criteria changed, when every changed value is written with it.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import socket
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from urllib.parse import urlparse

from cranesense.interfaces import PublisherError, ThreadedPublisher, url_port
from cranesense.interfaces.users import Users

log = logging.getLogger("cranesense.opcua")

NODESETS: tuple[str, ...] = (
    "Opc.Ua.Di.NodeSet2.xml",
    "Opc.Ua.Machinery.NodeSet2.xml",
    "Opc.Ua.Robotics.NodeSet2.xml",
    "Opc.Ua.CranesHoists.NodeSet2.xml",
)
"""The NodeSets in their import order (each needs the ones before it)."""
CRANES_HOISTS = "http://opcfoundation.org/UA/CranesHoists/"
DI = "http://opcfoundation.org/UA/DI/"
NAMESPACE = "urn:cranesense:opcua"
"""The cranesense namespace: the verdict and what OPC 40020 has no place for."""
CRANE_SYSTEM_TYPE = 2112  # CraneMotionDeviceSystemType in CranesHoists
CRANE_DEVICE_TYPE = 1392  # CraneMotionDeviceType
CRANE_AXIS_TYPE = 1369  # CraneAxisType
VERDICTS: tuple[str, ...] = ("SAFE", "WARNING", "DANGER", "UNKNOWN")
"""The values of the ``VerdictEnum`` enumeration, in order (as on the UDP wire)."""

# (browse name, verdict dict path, unit) of the cranesense Double variables
DOUBLES: tuple[tuple[str, tuple[str, str], str], ...] = (
    ("WheelLoadFL", ("indicators", "wheel_load_FL"), "N"),
    ("WheelLoadFR", ("indicators", "wheel_load_FR"), "N"),
    ("WheelLoadRL", ("indicators", "wheel_load_RL"), "N"),
    ("WheelLoadRR", ("indicators", "wheel_load_RR"), "N"),
    ("CornerLoadA1", ("indicators", "gantry_load_A1"), "N"),
    ("CornerLoadA2", ("indicators", "gantry_load_A2"), "N"),
    ("CornerLoadB1", ("indicators", "gantry_load_B1"), "N"),
    ("CornerLoadB2", ("indicators", "gantry_load_B2"), "N"),
    ("CornerLiftA1", ("indicators", "gantry_lift_A1"), "m"),
    ("CornerLiftA2", ("indicators", "gantry_lift_A2"), "m"),
    ("CornerLiftB1", ("indicators", "gantry_lift_B1"), "m"),
    ("CornerLiftB2", ("indicators", "gantry_lift_B2"), "m"),
    ("StabilityMargin", ("indicators", "stability_margin"), "1"),
    ("LateralOffset", ("indicators", "lateral_offset"), "m"),
    ("VerticalLift", ("indicators", "vertical_lift"), "m"),
    ("WindMean", ("advice", "wind_mean"), "m/s"),
    ("WindGust", ("advice", "wind_gust"), "m/s"),
    ("MaxTrolleyTorque", ("advice", "max_trolley_torque"), "N*m"),
    ("MaxGantryTorque", ("advice", "max_gantry_torque"), "N*m"),
    ("MaxSpeed", ("advice", "max_speed"), "m/s"),
    ("DataAge", ("", "data_age"), "s"),
)
LOAD_DEADBAND = 100.0
"""Default load deadband [N]: 0.125% of the preset's 80 kN trolley wheel load, 0.02% of its
520 kN corner load, below a load cell's accuracy (0.1-0.5% of its range) and 80 times finer
than the smallest load criterion (10% of the wheel load)."""
SPEED_LIMITS: tuple[str, ...] = (
    "SpeedLimitDirPlus",
    "SpeedLimitDirMinus",
    "SpeedLimitDirPlusSetpoint",
    "SpeedLimitDirMinusSetpoint",
)
"""The trolley axis' OPC 40020 speed-limit variables that carry the advised largest speed."""
SPEED_LIMIT_FLAGS: tuple[str, ...] = ("SpeedLimitEnabledDirPlus", "SpeedLimitEnabledDirMinus")
LOCALIZED = frozenset({"Manufacturer", "Model", "ComponentName"})
"""Identification properties whose type is LocalizedText (the others are String)."""


@dataclass(frozen=True)
class CraneInfo:
    """What the crane spec tells about the cranes served (identification, rated speeds).

    Parameters
    ----------
    name, description
        The crane spec's name and description (every crane id shares the spec).
    trolley_speed, gantry_speed
        Rated travel speeds [m/s].
    station
        The host the service runs on, part of each crane's ProductInstanceUri.
    """

    name: str = "unknown"
    description: str = ""
    trolley_speed: float | None = None
    gantry_speed: float | None = None
    station: str = field(default_factory=socket.gethostname)

    @classmethod
    def of(cls, spec) -> CraneInfo:
        """From a :class:`~cranesense.spec.CraneSpec`."""
        return cls(spec.name, spec.description, spec.trolley.max_speed, spec.gantry.max_speed)

    def identification(self, cid: int) -> dict[str, str]:
        """Crane `cid`'s OPC 40001-1 identification values; those the crane spec lacks are
        marked ``not given`` (see docs/interfaces.md)."""
        return {
            "Manufacturer": f"not given (crane spec {self.name!r} names none)",
            "Model": self.name,
            "SerialNumber": f"not given (cranesense crane id {cid})",
            "ProductInstanceUri": f"urn:cranesense:{self.station}:{self.name}:crane-{cid}",
            "AssetId": str(cid),
            "ComponentName": self.description or self.name,
        }


class OpcUaError(PublisherError):
    """The server could not start (a one-line message for the user)."""


@dataclass(frozen=True)
class OpcUaConfig:
    """How the OPC UA server listens and whom it lets in.

    Parameters
    ----------
    url
        ``opc.tcp://HOST:PORT`` (port 0: any free port, see :attr:`OpcUaServer.url`).
    users
        The users who may log in (user name and password).
    trust
        Folder of trusted client certificates (DER or PEM); None trusts none.
    pki
        Folder for the server's own certificate and key, made on first start.
    certificate, private_key
        The server's certificate (DER or PEM) and key (PEM), if given rather than made.
    insecure
        Also offer the ``None`` security policy (and anonymous log-in): for tests on one
        machine only.
    rate
        How often the values are written [Hz].
    crane
        The crane spec's identification and rated speeds.
    load_deadband
        Smallest change of a wheel or corner load that is written [N], unless the verdict or
        its criteria change with it; 0 writes every change.
    """

    url: str
    users: Users
    trust: Path | None
    pki: Path
    certificate: Path | None = None
    private_key: Path | None = None
    insecure: bool = False
    rate: float = 10.0
    crane: CraneInfo = CraneInfo()
    load_deadband: float = LOAD_DEADBAND


def parse_url(url: str) -> tuple[str, int]:
    """``opc.tcp://HOST:PORT`` -> (host, port); a ValueError says what is wrong."""
    u = urlparse(url)
    port = url_port(url, u)
    if u.scheme != "opc.tcp" or not u.hostname or port is None:
        raise ValueError(f"{url!r}: expected opc.tcp://HOST:PORT, e.g. opc.tcp://127.0.0.1:4840")
    return u.hostname, port


class OpcUaServer(ThreadedPublisher):
    """The OPC UA server as a :class:`~cranesense.interfaces.VerdictSink`."""

    thread_name = "cranesense-opcua"

    def __init__(self, config: OpcUaConfig) -> None:
        super().__init__()
        self.config = config
        self.url: str | None = None
        self.application_uri = f"urn:{socket.gethostname()}:cranesense"
        self.name = "opcua"
        self.counts = {"writes": 0}
        self._server = None
        self._cranes: dict[int, _Crane] = {}

    # -- the server's thread ----------------------------------------------------------

    def _main(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # the starter must hear of it, not hang
            if not self._ready.done():
                self._ready.set_exception(exc)
            else:
                log.exception("OPC UA server failed")

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        try:
            server = await self._setup()
            await server.start()
        except OSError as exc:
            raise OpcUaError(f"--opcua {self.config.url}: {exc.strerror or exc}") from None
        self._server = server
        sock = server.bserver._server.sockets[0].getsockname()  # the port, when 0 was asked
        host, _ = parse_url(self.config.url)
        self.url = f"opc.tcp://{host}:{sock[1]}"
        self._ready.set_result(None)
        period = 1.0 / self.config.rate
        try:
            while not self._stopping.is_set():
                try:
                    await asyncio.wait_for(self._stopping.wait(), period)
                except TimeoutError:
                    pass
                try:
                    await self._publish()
                except Exception:  # one bad write must not end the server
                    log.exception("OPC UA update failed")
        finally:
            await server.stop()

    async def _setup(self):
        from asyncua import Server, ua
        from asyncua.crypto.truststore import TrustStore
        from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

        for name in ("asyncua", "asyncua.server", "asyncua.common"):
            logging.getLogger(name).setLevel(logging.ERROR)  # type-import chatter
        cfg = self.config
        parse_url(cfg.url)
        server = Server(user_manager=_UserManager(cfg.users))
        await server.init()
        server.set_server_name("cranesense")
        await server.set_application_uri(self.application_uri)
        server.set_endpoint(cfg.url)
        cert, key = await self._certificate()
        try:
            await server.load_certificate(str(cert))
        except (OSError, ValueError) as exc:
            raise OpcUaError(f"--opcua-cert {cert}: {_first_line(exc)}") from None
        try:
            await server.load_private_key(str(key))
        except (OSError, ValueError, TypeError) as exc:
            raise OpcUaError(f"--opcua-key {key}: {_first_line(exc)}") from None
        P = ua.SecurityPolicyType
        policies = [
            P.Basic256Sha256_SignAndEncrypt,
            P.Aes128Sha256RsaOaep_SignAndEncrypt,
            P.Aes256Sha256RsaPss_SignAndEncrypt,
        ]
        if cfg.insecure:
            policies.append(P.NoSecurity)
            log.warning(
                "OPC UA: --opcua-insecure: a None endpoint without signing or encryption is "
                "on (log-in still needs a user and password); for a test bench only"
            )
        server.set_security_policy(policies)
        # user name and password only: anonymous is refused on every endpoint
        server.set_identity_tokens([ua.UserNameIdentityToken])
        store = TrustStore([cfg.trust] if cfg.trust is not None else [], [])
        try:
            await store.load()
        except ValueError as exc:  # a key or another file among the certificates
            raise OpcUaError(f"--opcua-trust {cfg.trust}: {exc}") from None
        O = CertificateValidatorOptions
        # key-usage checks are left out: common clients' certificates lack non-repudiation
        server.set_certificate_validator(
            CertificateValidator(
                O.TIME_RANGE | O.URI | O.TRUSTED | O.REVOKED | O.PEER_CLIENT, store
            )
        )
        folder = resources.files("cranesense.interfaces.nodesets")
        for name in NODESETS:
            with resources.as_file(folder.joinpath(name)) as path:
                await server.import_xml(str(path))
        await server.load_data_type_definitions()
        self._ns = await server.register_namespace(NAMESPACE)
        self._ch = await server.get_namespace_index(CRANES_HOISTS)
        self._di = await server.get_namespace_index(DI)
        self._verdict_type = await _verdict_enum(server, self._ns)
        return server

    async def _certificate(self) -> tuple[Path, Path]:
        """The server's certificate and key: the given ones, or made (once) in the pki folder."""
        cfg = self.config
        if cfg.certificate is not None and cfg.private_key is not None:
            return cfg.certificate, cfg.private_key
        from asyncua.crypto.cert_gen import setup_self_signed_certificate
        from cryptography.x509.oid import ExtendedKeyUsageOID

        cfg.pki.mkdir(parents=True, exist_ok=True)
        cert, key = cfg.pki / "server-cert.der", cfg.pki / "server-key.pem"
        made = not cert.exists()
        await setup_self_signed_certificate(
            key,
            cert,
            self.application_uri,
            socket.gethostname(),
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH],
            {"commonName": "cranesense OPC UA server", "organizationName": "cranesense"},
        )
        key.chmod(0o600)
        if made:
            log.warning("OPC UA: made the server certificate %s (give it to the clients)", cert)
        return cert, key

    async def _publish(self) -> None:
        for cid, verdict in self.pending.take().items():
            crane = self._cranes.get(cid)
            if crane is None:
                crane = self._cranes[cid] = await self._add_crane(cid)
                # making a crane's nodes takes tens of ms: let clients be served between
                await asyncio.sleep(0)
            self.counts["writes"] += await crane.write(verdict)

    async def _add_crane(self, cid: int) -> _Crane:
        from asyncua import ua

        server, ns, ch, di = self._server, self._ns, self._ch, self._di
        qn = ua.QualifiedName
        system = await server.nodes.objects.add_object(
            ua.NodeId(f"crane{cid}", ns),
            qn(f"Crane {cid}", ns),
            ua.NodeId(CRANE_SYSTEM_TYPE, ch),
            instantiate_optional=False,
        )
        params = await system.get_child(f"{di}:ParameterSet")
        global_limit = await params.add_variable(
            ua.NodeId(f"crane{cid}.ParameterSet.SpeedLimitGlobalEnabled", ns),
            qn("SpeedLimitGlobalEnabled", ch),
            False,
        )
        devices = await system.get_child(
            f"{await server.get_namespace_index('http://opcfoundation.org/UA/Robotics/')}"
            ":MotionDevices"
        )
        device = await devices.add_object(
            ua.NodeId(f"crane{cid}.Crane", ns),
            qn("Crane", ns),
            ua.NodeId(CRANE_DEVICE_TYPE, ch),
            instantiate_optional=False,
        )
        axes_folder = await device.get_child(
            f"{await server.get_namespace_index('http://opcfoundation.org/UA/Robotics/')}:Axes"
        )
        axes = {}
        for name in ("Trolley", "Gantry"):
            axes[name] = await axes_folder.add_object(
                ua.NodeId(f"crane{cid}.{name}", ns),
                qn(name, ns),
                ua.NodeId(CRANE_AXIS_TYPE, ch),
                instantiate_optional=True,
            )
        info = self.config.crane
        await self._identify(system, device, info.identification(cid))
        trolley = await axes["Trolley"].get_child(f"{di}:ParameterSet")
        gantry = await axes["Gantry"].get_child(f"{di}:ParameterSet")
        limits = [(await trolley.get_child(f"{ch}:{n}")).nodeid for n in SPEED_LIMITS]
        flags = [(await trolley.get_child(f"{ch}:{n}")).nodeid for n in SPEED_LIMIT_FLAGS]
        flags.append(global_limit.nodeid)
        gantry_limits = [(await gantry.get_child(f"{ch}:{n}")).nodeid for n in SPEED_LIMITS]
        gantry_flags = [(await gantry.get_child(f"{ch}:{n}")).nodeid for n in SPEED_LIMIT_FLAGS]
        for params, rated in ((trolley, info.trolley_speed), (gantry, info.gantry_speed)):
            if rated is not None:
                node = await params.get_child(f"{ch}:RatedSpeed")
                await node.write_value(
                    ua.DataValue(ua.Variant(float(rated), ua.VariantType.Double))
                )
        for nodeid in (*limits, *flags, *gantry_limits, *gantry_flags):
            # the model lets clients write the setpoints: here cranesense is the one that does
            node = server.get_node(nodeid)
            for attr in (ua.AttributeIds.AccessLevel, ua.AttributeIds.UserAccessLevel):
                await node.write_attribute(attr, ua.DataValue(ua.Variant(1, ua.VariantType.Byte)))
        own = {}

        async def var(name: str, value, vtype, unit: str = "", rank: int = -1, datatype=None):
            node = await system.add_variable(
                ua.NodeId(f"crane{cid}.{name}", ns),
                qn(name, ns),
                ua.Variant(value, vtype),
                datatype=datatype,
            )
            if unit:
                await node.write_attribute(
                    ua.AttributeIds.Description,
                    ua.DataValue(ua.Variant(ua.LocalizedText(f"[{unit}]"))),
                )
            if rank != -1:
                await node.write_value_rank(rank)
                await node.write_array_dimensions([0])
            own[name] = node.nodeid
            return node

        await var(
            "Verdict",
            VERDICTS.index("UNKNOWN"),
            ua.VariantType.Int32,
            datatype=self._verdict_type,
        )
        await var("Reasons", [], ua.VariantType.String, rank=1)
        await var("Criteria", [], ua.VariantType.String, rank=1)
        for name, _, unit in DOUBLES:
            await var(name, math.nan, ua.VariantType.Double, unit)
        await var("StopRecommended", False, ua.VariantType.Boolean)
        gantry = (gantry_limits, gantry_flags, info.gantry_speed)
        return _Crane(server, own, limits, flags, gantry, self.config.load_deadband)

    async def _identify(self, system, device, values: dict[str, str]) -> None:
        """Write the identification to the crane's Identification (adding the optional
        properties) and to its motion device's Manufacturer and SerialNumber."""
        from asyncua import ua

        di, ns = self._di, self._ns
        ident = await system.get_child(f"{di}:Identification")
        have = {(await c.read_browse_name()).Name: c for c in await ident.get_children()}
        for name, value in values.items():
            variant = ua.Variant(
                ua.LocalizedText(value) if name in LOCALIZED else value,
                ua.VariantType.LocalizedText if name in LOCALIZED else ua.VariantType.String,
            )
            if name in have:
                await have[name].write_value(ua.DataValue(variant))
            else:
                sid = system.nodeid.Identifier
                await ident.add_property(
                    ua.NodeId(f"{sid}.Identification.{name}", ns),
                    ua.QualifiedName(name, di),
                    variant,
                )
        for parent in (device, await device.get_child(f"{di}:Identification")):
            for name in ("Manufacturer", "SerialNumber"):
                node = await parent.get_child(f"{di}:{name}")
                text = values[name]
                dtype = await node.read_data_type()
                value = ua.LocalizedText(text) if dtype == ua.NodeId(21) else text
                await node.write_value(value)


class _Crane:
    """One crane's nodes and the values last written to them (each written when it changes).

    The values are kept in one list in a fixed order (no look-up by NodeId per value); the
    DataValues written are never changed afterwards, so the server's subscriptions need not
    copy them (:func:`_sealed`).
    """

    def __init__(
        self, server, own: dict, limits: list, flags: list, gantry: tuple, deadband: float
    ) -> None:
        from asyncua import ua

        self.server = server
        self.gantry_limits, self.gantry_flags, self.gantry_rated = gantry
        T = ua.VariantType
        self.n_limits, self.n_flags = len(limits), len(flags)
        # (node, type, deadband) in the order write() lists the values; the verdict first
        self.slots: list[tuple[object, object, float]] = [
            (own["Verdict"], T.Int32, 0.0),
            (own["Criteria"], T.String, 0.0),
            (own["Reasons"], T.String, 0.0),
            (own["StopRecommended"], T.Boolean, 0.0),
            *[(own[name], T.Double, deadband if unit == "N" else 0.0) for name, _, unit in DOUBLES],
            *[(n, T.Double, 0.0) for n in limits],
            *[(n, T.Boolean, 0.0) for n in flags],
            *[(n, T.Double, 0.0) for n in self.gantry_limits],
            *[(n, T.Boolean, 0.0) for n in self.gantry_flags],
        ]
        self.last: list = [_UNWRITTEN] * len(self.slots)
        self._value, self._variant = _sealed(), ua.Variant
        self._good = ua.StatusCode()
        self._no_data = ua.StatusCode(ua.StatusCodes.BadNoData)
        self._null = ua.Variant(None, T.Null)

    def values(self, v: dict) -> list:
        """The values of verdict `v` in the order of :attr:`slots` (NaN: not known)."""
        advice = v.get("advice") or {}
        groups = {"indicators": v.get("indicators") or {}, "advice": advice, "": v}
        unknown = v["verdict"] == "UNKNOWN"
        values: list = [
            VERDICTS.index(v["verdict"]),
            list(v.get("criteria", ())),
            list(v.get("reasons", ())),
            bool(advice.get("stop_recommended", False)),
        ]
        for _, (group, key), _ in DOUBLES:
            x = groups[group].get(key)
            values.append(math.nan if x is None else float(x))
        speed = advice.get("max_speed")
        speed = math.nan if speed is None or unknown else float(speed)
        torque = advice.get("max_gantry_torque")
        if unknown or (torque is None and not advice.get("stop_recommended")):
            gantry, limited = math.nan, False
        elif advice.get("stop_recommended") or (torque is not None and torque <= 0.0):
            gantry, limited = 0.0, True
        else:
            rated = self.gantry_rated
            gantry, limited = (math.nan if rated is None else float(rated)), False
        values += [speed] * self.n_limits
        values += [math.isfinite(speed)] * self.n_flags
        # the advice has no gantry speed (max_speed is the trolley's stop): the gantry is
        # limited to 0 where the advice lets it not move, else left at its rated speed
        values += [gantry] * len(self.gantry_limits)
        values += [limited] * len(self.gantry_flags)
        return values

    async def write(self, v: dict) -> int:
        """Write what changed in verdict `v`; returns how many values were written."""
        when = datetime.fromtimestamp(v.get("issued", 0.0), UTC)
        values = self.values(v)
        last = self.last
        # a changed verdict or criteria carries every changed value with it (no deadband)
        forced = values[0] != last[0] or values[1] != last[1]
        write = self.server.write_attribute_value
        sealed, variant, good = self._value, self._variant, self._good
        n = 0
        for k, value in enumerate(values):
            old = last[k]
            if value == old:
                continue
            node, vtype, deadband = self.slots[k]
            if value != value:  # NaN: no value, bad quality rather than a NaN a PLC might use
                if old != old:
                    continue
                dv = sealed(self._null, self._no_data, when)
            else:
                if (
                    deadband
                    and not forced
                    and old.__class__ is float
                    and old == old
                    and abs(value - old) <= deadband
                ):
                    continue
                dv = sealed(variant(value, vtype), good, when)
            last[k] = value
            await write(node, dv)
            n += 1
        return n


_UNWRITTEN = object()
"""What a crane's values are before their first write (equal to no value)."""


@functools.cache
def _sealed():
    """A DataValue class whose copies are the value itself.

    asyncua's monitored items deep-copy every value written to a subscribed node, "to prevent
    referencing the inner value" should the writer change it later; that copy of a DataValue
    with its timestamp took a third of the server's time. The values written here are made for
    one write and never changed (the next write makes a new one), so sharing them is safe. The
    encoding goes by the declared field types, so the subclass encodes as a DataValue.
    """
    from asyncua import ua

    class SealedDataValue(ua.DataValue):
        __slots__ = ()

        def __copy__(self):
            return self

        def __deepcopy__(self, memo):
            return self

    return SealedDataValue


def _first_line(exc: BaseException) -> str:
    text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    return text.strip().splitlines()[0].split(". See ")[0]


async def _verdict_enum(server, ns: int):
    """The ``VerdictEnum`` enumeration data type (SAFE, WARNING, DANGER, UNKNOWN)."""
    from asyncua.common.structures104 import new_enum

    node = await new_enum(server, ns, "VerdictEnum", list(VERDICTS))
    await server.load_data_type_definitions()
    return node.nodeid


class _UserManager:
    """asyncua's user check: a known user with the right password, nobody else."""

    def __init__(self, users: Users) -> None:
        self.users = users

    def get_user(self, iserver, username=None, password=None, certificate=None):
        from asyncua.crypto.permission_rules import User, UserRole

        if username is None or password is None:
            return None
        if isinstance(password, bytes):
            password = password.decode("utf-8", "replace")
        if self.users.check(username, password):
            return User(role=UserRole.User, name=username)
        log.warning("OPC UA: refused log-in of user %r", username)
        return None
