"""Real components for the interface tests: a mosquitto broker, a Sparkplug subscriber that
decodes with its own compile of the Tahu .proto, client certificates for OPC UA and a SCADA
client that logs in with one (also used by benchmarks/)."""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.cli.test_serve import free_port

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
PROTO = Path(__file__).parents[2] / "src/cranesense/interfaces/proto/sparkplug_b.proto"
MQTT_USER, MQTT_PASSWORD = "edge", "s3cret-broker-pw"


def need_mosquitto() -> None:
    if not Path(MOSQUITTO).exists():
        if os.environ.get("CI"):
            raise AssertionError("mosquitto is not installed (the README's test command does)")
        pytest.skip("Debian mosquitto is not installed (the README's test command installs it)")


class Broker:
    """mosquitto on 127.0.0.1 with a password file; kill() and start() keep the port."""

    def __init__(self, folder: Path) -> None:
        self.port = free_port(socket.SOCK_STREAM)
        self.folder = folder
        passwd = folder / "passwd"
        passwd.write_text(f"{MQTT_USER}:{MQTT_PASSWORD}\n")
        subprocess.run(["mosquitto_passwd", "-U", str(passwd)], check=True, timeout=30)
        passwd.chmod(0o600)
        self.conf = folder / "mosquitto.conf"
        self.conf.write_text(
            f"listener {self.port} 127.0.0.1\nallow_anonymous false\npassword_file {passwd}\n"
            "persistence false\nlog_type error\n" + ("user root\n" if os.geteuid() == 0 else "")
            # as root, mosquitto would drop to its own user, who cannot read the test folder
        )
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [MOSQUITTO, "-c", str(self.conf)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), 0.5).close()
                return
            except OSError:
                if self.proc.poll() is not None:
                    raise AssertionError(f"mosquitto ended: {self.proc.stderr.read()}") from None
                time.sleep(0.05)
        raise AssertionError("mosquitto did not come up")

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"


@pytest.fixture
def broker(tmp_path):
    need_mosquitto()
    b = Broker(tmp_path)
    b.start()
    try:
        yield b
    finally:
        b.kill()


@pytest.fixture(scope="session")
def sparkplug_payload(tmp_path_factory):
    """The Payload class compiled here from the .proto (not the project's generated module)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    out = tmp_path_factory.mktemp("proto") / "sparkplug.desc"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "grpc_tools.protoc",
            f"-I{PROTO.parent}",
            f"--descriptor_set_out={out}",
            str(PROTO),
        ],
        check=True,
        timeout=60,
    )
    files = descriptor_pb2.FileDescriptorSet.FromString(out.read_bytes())
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(
        pool.FindMessageTypeByName("org.eclipse.tahu.protobuf.Payload")
    )


class Subscriber:
    """A paho-mqtt client on ``spBv1.0/#`` keeping (topic, decoded payload) in order."""

    def __init__(self, port: int, payload_class) -> None:
        import paho.mqtt.client as mqtt

        self.payload_class = payload_class
        self.messages: list[tuple[str, object]] = []
        self.lock = threading.Lock()
        self.subscribed = threading.Event()
        c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"test-sub-{port}")
        c.username_pw_set(MQTT_USER, MQTT_PASSWORD)
        c.on_connect = lambda cl, *a: cl.subscribe("spBv1.0/#", qos=1)
        c.on_subscribe = lambda *a: self.subscribed.set()
        c.on_message = self._on_message
        c.reconnect_delay_set(0.1, 0.5)
        c.connect_async("127.0.0.1", port, keepalive=5)
        c.loop_start()
        self.client = c
        assert self.subscribed.wait(10), "the subscriber did not subscribe"

    def _on_message(self, client, userdata, msg) -> None:
        from google.protobuf.message import DecodeError

        try:
            payload = self.payload_class.FromString(msg.payload)
        except DecodeError:  # the tests' own malformed command
            payload = None
        with self.lock:
            self.messages.append((msg.topic, payload))

    def of(self, kind: str, device: str | None = None) -> list:
        with self.lock:
            return [
                (t, p)
                for t, p in self.messages
                if t.split("/")[2] == kind and (device is None or t.endswith("/" + device))
            ]

    def wait(self, fn, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = fn()
            if value:
                return value
            time.sleep(0.05)
        with self.lock:
            seen = [t for t, _ in self.messages][-20:]
        raise AssertionError(f"timed out waiting for {what}; last topics {seen}")

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


@pytest.fixture
def subscriber(broker, sparkplug_payload):
    s = Subscriber(broker.port, sparkplug_payload)
    try:
        yield s
    finally:
        s.close()


def metric_values(payload, names: dict[int, str]) -> dict[str, object]:
    """A payload's metrics by name (DDATA's aliases looked up in `names`)."""
    out = {}
    for m in payload.metrics:
        name = m.name or names.get(m.alias, f"alias {m.alias}")
        kind = m.WhichOneof("value")
        out[name] = None if m.is_null or kind is None else getattr(m, kind)
    return out


def make_client_certificate(
    folder: Path, name: str, uri: str, keys: Path | None = None
) -> tuple[Path, Path]:
    """A self-signed OPC UA client certificate (DER, in `folder`) and key (PEM, in `keys`)."""
    import asyncio

    from asyncua.crypto.cert_gen import setup_self_signed_certificate
    from cryptography.x509.oid import ExtendedKeyUsageOID

    keys = keys if keys is not None else folder.parent
    cert, key = folder / f"{name}.der", keys / f"{name}-key.pem"
    asyncio.run(
        setup_self_signed_certificate(
            key, cert, uri, "localhost", [ExtendedKeyUsageOID.CLIENT_AUTH], {"commonName": name}
        )
    )
    return cert, key


@contextlib.asynccontextmanager
async def scada(
    url: str,
    cert: str | Path,
    key: str | Path,
    user: str,
    password: str,
    uri: str,
    timeout: float = 10.0,
):
    """An asyncua client logged in as `user` over Basic256Sha256 Sign&Encrypt with the client
    certificate `cert` (application URI `uri`); yields (client, cranesense namespace index)."""
    from asyncua import Client, ua
    from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256

    from cranesense.interfaces.opcua import NAMESPACE

    c = Client(url, timeout=timeout)
    c.application_uri = uri
    c.set_user(user)
    c.set_password(password)
    await c.set_security(
        SecurityPolicyBasic256Sha256,
        str(cert),
        str(key),
        mode=ua.MessageSecurityMode.SignAndEncrypt,
    )
    async with c:
        yield c, await c.get_namespace_index(NAMESPACE)


async def crane_object(c, ns: int, cid: int, timeout: float = 30.0):
    """Crane `cid`'s object, once the server has made it (it appears with its first verdict)."""
    from asyncua import ua

    deadline = time.monotonic() + timeout
    while True:
        try:
            return await c.nodes.objects.get_child(f"{ns}:Crane {cid}")
        except ua.UaStatusCodeError:
            if time.monotonic() > deadline:
                raise AssertionError(f"no Crane {cid} in the address space") from None
            await asyncio.sleep(0.1)
