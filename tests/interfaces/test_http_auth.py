"""Bearer tokens and TLS on the HTTP API; the users file; the new options' one-line errors."""

from __future__ import annotations

import datetime
import socket
import ssl
import subprocess
import urllib.error
import urllib.request

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from cranesense.interfaces.http_auth import TokenError, load_tokens
from cranesense.interfaces.users import Users, UsersError, add_user, parse
from tests.cli.test_serve import CLI, free_port

TOKEN = "a-long-enough-token-for-tests-42"


def self_signed(folder):
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")])
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=1))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName(
                [x509.IPAddress(__import__("ipaddress").ip_address("127.0.0.1"))]
            ),
            critical=False,
        )
        .sign(key, hashes.SHA256())
    )
    c, k = folder / "cert.pem", folder / "key.pem"
    c.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    k.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    return c, k


def test_https_with_tokens_401_without_one(tmp_path):
    cert, key = self_signed(tmp_path)
    (tmp_path / "tokens").write_text(f"# operators\n{TOKEN}\n")
    udp, web = free_port(), free_port(socket.SOCK_STREAM)
    proc = subprocess.Popen(
        [*CLI, "serve", "--model", "gaps", "--db", str(tmp_path / "s.db"),
         "--listen", f"127.0.0.1:{udp}", "--http", f"127.0.0.1:{web}",
         "--http-tokens", str(tmp_path / "tokens"), "--tls-cert", str(cert),
         "--tls-key", str(key)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    ctx = ssl.create_default_context(cafile=str(cert))
    base = f"https://127.0.0.1:{web}"

    def get(path, token):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        req = urllib.request.Request(base + path, headers=headers)
        with urllib.request.urlopen(req, timeout=5, context=ctx) as r:
            return r.status, r.read()

    try:
        import time

        deadline = time.monotonic() + 60
        while True:
            try:
                get("/", None)
                break
            except OSError:
                assert proc.poll() is None, proc.stderr.read()
                assert time.monotonic() < deadline, "no HTTPS"
                time.sleep(0.2)
        status, page = get("/", None)  # the page itself asks for the token
        assert status == 200 and b'id="token"' in page
        for path in ("/health", "/cranes", "/metrics", "/events", "/history?crane=1"):
            for bad in (None, "wrong-token-wrong-token-wrong"):
                with pytest.raises(urllib.error.HTTPError) as err:
                    get(path, bad)
                assert err.value.code == 401
        assert get("/health", TOKEN)[0] == 200
        with pytest.raises(OSError):  # plain HTTP is not served
            urllib.request.urlopen(f"http://127.0.0.1:{web}/health", timeout=5)
    finally:
        proc.kill()
        proc.wait(10)


def test_users_file_holds_salted_hashes_only(tmp_path):
    f = tmp_path / "users"
    assert add_user(f, "alice", "password one") is True
    add_user(f, "bob", "password one")
    assert add_user(f, "alice", "password two") is False
    text = f.read_text()
    # the passwords hold a space, which base64 salts and hashes never do
    assert "password one" not in text and "password two" not in text
    assert (f.stat().st_mode & 0o777) == 0o600
    hashes = parse(text)
    assert hashes["alice"] != hashes["bob"]  # the same password, salted apart
    users = Users.load(f)
    assert users.check("alice", "password two") and not users.check("alice", "password one")
    assert not users.check("carol", "password one") and not users.check(None, None)
    with pytest.raises(UsersError, match="user name"):
        add_user(f, "bad name", "password one")
    with pytest.raises(UsersError, match="at least 8"):
        add_user(f, "dave", "1234567")
    assert "dave" not in Users.load(f).hashes
    f.write_text("alice:plaintext\n")
    with pytest.raises(UsersError, match="line 1"):
        Users.load(f)
    f.write_bytes(bytes(range(128, 256)))  # not a text file: one line naming it, no traceback
    with pytest.raises(UsersError, match="not a text file"):
        Users.load(f)
    with pytest.raises(UsersError, match="not a text file"):
        add_user(f, "carol", "password three")
    tokens = tmp_path / "tokens"
    tokens.write_bytes(bytes(range(128, 256)))
    with pytest.raises(TokenError, match=r"--http-tokens .*not a text file"):
        load_tokens(tokens)


def test_interface_options_are_one_line_errors(tmp_path, cli_error):
    users, trust = tmp_path / "users", tmp_path / "trust"
    add_user(users, "op", "op password")
    trust.mkdir()
    (tmp_path / "short").write_text("abc\n")
    (tmp_path / "creds").write_text("no colon here\n")
    base = ["serve", "--model", "gaps", "--db", str(tmp_path / "x.db")]
    for args in (
        ["--http", "0.0.0.0:8080"],
        ["--http-tokens", str(tmp_path / "short")],
        ["--opcua", "http://127.0.0.1:4840"],
        ["--opcua", "opc.tcp://127.0.0.1:4840", "--opcua-users", str(users)],
        ["--opcua-insecure"],
        [
            "--opcua",
            "opc.tcp://127.0.0.1:4840",
            "--opcua-users",
            str(users),
            "--opcua-trust",
            str(trust),
            "--opcua-deadband",
            "-1",
        ],
        ["--mqtt", "mqtt://127.0.0.1:1883", "--mqtt-credentials", str(tmp_path / "creds")],
        ["--mqtt", "mqtt://127.0.0.1:1883", "--mqtt-node", "a/b"],
        ["--mqtt", "mqtt://127.0.0.1:99999"],
        ["--opcua", "opc.tcp://127.0.0.1:99999", "--opcua-users", str(users)],
    ):
        line = cli_error([*base, *args])
        assert args[0] in line or args[-2] in line, (args, line)
        assert "--opcua-deadband" not in args or "--opcua-deadband -1" in line, line
        if ":99999" in " ".join(args):
            assert f"{args[0]} {args[1]!r}: the port must be 0-65535" in line, line
