"""The service's sockets and JSON: one UDP bind for the service and the worker pool's
dispatcher, the port split over workers by crane id in the kernel, the kernel's count of
datagrams a socket dropped, and the HTTP API's JSON writer (non-finite numbers as ``null``)."""

from __future__ import annotations

import contextlib
import ctypes
import socket
import struct
import sys

import orjson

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
SO_MEMINFO: int | None = getattr(socket, "SO_MEMINFO", 55 if sys.platform == "linux" else None)
"""Linux's option (4.12 and later) for a socket's memory figures, ``struct sk_meminfo`` (the
generic value: Python does not name it); None elsewhere."""
_SK_MEMINFO_DROPS = 8  # its index of the datagrams dropped at the socket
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


SO_ATTACH_REUSEPORT_CBPF: int | None = getattr(
    socket, "SO_ATTACH_REUSEPORT_CBPF", 51 if sys.platform == "linux" else None
)
"""Linux's option (4.5 and later) for a classic BPF program that picks the socket of a
``SO_REUSEPORT`` group for each datagram (the generic value: Python does not name it)."""
_BPF = struct.Struct("HBBI")  # struct sock_filter: code, jt, jf, k


def crane_id_program(n: int, offset: int = 8) -> bytes:
    """Classic BPF: the little-endian ``<u4`` at ``offset`` of the UDP payload, modulo ``n``.

    The program returns a socket's index in its ``SO_REUSEPORT`` group (the order the sockets
    were bound in); a datagram too short to hold the id returns 0. The kernel runs it with
    the payload at offset 0.
    """
    ld_b, st, ldx_m = 0x30, 0x02, 0x61  # BPF_LD|B|ABS, BPF_ST, BPF_LDX|MEM
    lsh, or_x, mod, ret_a = 0x64, 0x4C, 0x94, 0x16  # BPF_ALU|LSH|K, |OR|X, |MOD|K; RET|A
    code = [(ld_b, offset), (st, 0)]
    for byte in (1, 2, 3):  # A |= payload[offset + byte] << 8 * byte, through M[0]
        code += [(ld_b, offset + byte), (lsh, 8 * byte), (ldx_m, 0), (or_x, 0), (st, 0)]
    code += [(mod, n), (ret_a, 0)]
    return b"".join(_BPF.pack(c, 0, 0, k) for c, k in code)


def bind_steered(
    address: tuple[str, int], receive_buffer: int, n: int, offset: int = 8
) -> list[socket.socket] | None:
    """``n`` UDP sockets on one port, each datagram going to socket ``crane id % n``.

    The kernel picks the socket (``SO_REUSEPORT`` with :func:`crane_id_program`), so a crane
    always lands on the same one whichever address and port it sends from, and nothing is
    read twice. None where the system cannot (not Linux, or before 4.5); OSError if the port
    is taken, as :func:`bind_udp` (a port already shared is refused too: another group on it
    would split the cranes with us).
    """
    if SO_ATTACH_REUSEPORT_CBPF is None or not hasattr(socket, "SO_REUSEPORT"):
        return None
    bind_udp(address, 0).close()  # taken (by anyone, with or without SO_REUSEPORT): OSError
    host, port = address
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    socks: list[socket.socket] = []
    try:
        for _ in range(n):
            sock = socket.socket(family, socket.SOCK_DGRAM)
            socks.append(sock)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.setblocking(False)
            sock.bind((host, socks[0].getsockname()[1] if len(socks) > 1 else port))
            grow_receive_buffer(sock, receive_buffer)
        program = crane_id_program(n, offset)
        buf = ctypes.create_string_buffer(program)
        fprog = struct.pack("HL", len(program) // _BPF.size, ctypes.addressof(buf))
        socks[0].setsockopt(socket.SOL_SOCKET, SO_ATTACH_REUSEPORT_CBPF, fprog)
    except OSError:
        for sock in socks:
            sock.close()
        if len(socks) == n:  # bound, but the program was refused: the dispatcher instead
            return None
        raise
    return socks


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


def receive_drops(sock: socket.socket) -> int | None:
    """Datagrams the kernel dropped at ``sock`` since it was made (its receive buffer full
    when they came, or their memory refused), or None where the system does not tell.

    The count is the socket's own (``SK_MEMINFO_DROPS``), so it names the datagrams lost
    before the service could read them, which no count of what was read can show.
    """
    if SO_MEMINFO is None:
        return None
    size = 4 * (_SK_MEMINFO_DROPS + 1)
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 64)
    except OSError:  # before Linux 4.12, or a closed socket
        return None
    if len(raw) < size:
        return None
    return struct.unpack_from(f"={_SK_MEMINFO_DROPS + 1}I", raw)[_SK_MEMINFO_DROPS]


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


_JSON_OPTIONS = orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY


def dumps(obj: object) -> str:
    """JSON of ``obj`` with every non-finite float written as ``null``.

    orjson writes NaN and infinities as ``null`` itself and takes numpy scalars and arrays; a
    worker's cards at 65 cranes take it 0.2 ms, against 3.8 ms with a Python walk before
    ``json.dumps`` (README, "The workers' cards").
    """
    return orjson.dumps(obj, option=_JSON_OPTIONS).decode()
