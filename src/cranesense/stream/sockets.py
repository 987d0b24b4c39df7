"""The service's sockets and JSON: one UDP bind for the service and the worker pool's
dispatcher, and the HTTP API's JSON writer (non-finite numbers as ``null``)."""

from __future__ import annotations

import contextlib
import json
import math
import socket


def bind_udp(address: tuple[str, int], receive_buffer: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``address`` (IPv6 where the host has a colon),
    with a receive buffer of ``receive_buffer`` bytes asked for; OSError if it cannot bind."""
    host, port = address
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    grow_receive_buffer(sock, receive_buffer)
    return sock


def grow_receive_buffer(sock: socket.socket | None, size: int) -> None:
    """Ask for a large receive buffer (beyond the system cap where permitted)."""
    if sock is None:
        return
    force = getattr(socket, "SO_RCVBUFFORCE", None)
    try:
        sock.setsockopt(socket.SOL_SOCKET, force if force is not None else socket.SO_RCVBUF, size)
    except (OSError, PermissionError):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)


def dumps(obj: object) -> str:
    """JSON of ``obj`` with every non-finite float written as ``null``."""

    def clean(o: object) -> object:
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        return o

    return json.dumps(clean(obj))
