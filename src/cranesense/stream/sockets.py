"""The service's sockets and JSON: one UDP bind for the service and the worker pool's
dispatcher, and the HTTP API's JSON writer (non-finite numbers as ``null``)."""

from __future__ import annotations

import contextlib
import json
import math
import socket
import struct
import sys

SO_TIMESTAMPNS: int | None = getattr(
    socket, "SO_TIMESTAMPNS", 35 if sys.platform == "linux" else None
)
"""Linux's option (and control message type) for the kernel's receive time of a datagram
(the generic value: Python does not name it); None elsewhere."""
SO_RCVBUFFORCE: int | None = getattr(
    socket, "SO_RCVBUFFORCE", 33 if sys.platform == "linux" else None
)
"""Linux's option for a receive buffer beyond ``net.core.rmem_max`` (needs CAP_NET_ADMIN; the
generic value: Python does not name it); None elsewhere."""
_TIMESPEC = struct.Struct("@qq")
ANCILLARY_SIZE = socket.CMSG_SPACE(_TIMESPEC.size)
"""Room for one arrival stamp in ``recvmsg``'s ancillary data [bytes]."""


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


def stamp_arrivals(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram with its arrival time; False where it cannot.

    The stamp is the wall-clock time the datagram reached the socket: a datagram that
    waited in the receive buffer while the service was busy is timed from then, not from
    when it was read. Linux turns stamping on a moment after the first socket asks (a
    deferred switch): a datagram in that moment is stamped when read.
    """
    if SO_TIMESTAMPNS is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def arrival_time(ancillary: list[tuple[int, int, bytes]]) -> float | None:
    """The arrival stamp [s, Unix time] in ``recvmsg``'s ancillary data, or None."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack_from(data)
            return sec + nsec * 1e-9
    return None


def grow_receive_buffer(sock: socket.socket | None, size: int) -> None:
    """Ask for a large receive buffer (beyond the system cap where permitted)."""
    if sock is None:
        return
    force = SO_RCVBUFFORCE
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
