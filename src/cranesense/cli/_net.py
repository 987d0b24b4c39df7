"""Command-line parsing of network addresses and key files."""

from __future__ import annotations

import ipaddress
from pathlib import Path

from cranesense.cli._common import fail


def parse_address(text: str, option: str, to: bool = False) -> tuple[str, int]:
    """``HOST:PORT`` -> ``(host, port)``; a mistake is a one-line error naming the option.

    ``to``: an address to send to, where port 0 (any free port, for listening) means nothing.
    """
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        fail(f"{option} = {text!r}: expected HOST:PORT, e.g. 127.0.0.1:47800")
    try:
        number = int(port)
    except ValueError:
        fail(f"{option} = {text!r}: port {port!r} is not a number")
    if not 0 <= number <= 65535:
        fail(f"{option} = {text!r}: port must be within 0..65535")
    if to and number == 0:
        fail(f"{option} = {text!r}: port 0 is no destination; give the receiver's port")
    host = host.strip("[]")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            fail(f"{option} = {text!r}: {host!r} is not an IP address")
    return host, number


def read_key(path: Path | None) -> bytes | None:
    """The shared HMAC key from a file (raw bytes, a trailing newline removed)."""
    if path is None:
        return None
    try:
        key = path.read_bytes().rstrip(b"\r\n")
    except OSError as exc:
        fail(f"--key-file {path}: {exc.strerror or exc}")
    if len(key) < 16:
        fail(f"--key-file {path}: the key has {len(key)} bytes, at least 16 are needed")
    return key
