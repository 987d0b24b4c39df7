"""How the parent of ``serve --workers N`` should hand datagrams to its workers.

Two ways, measured in one run on loopback:

* the dispatcher by crane id: per datagram one ``recv`` from the public socket, the crane id
  from the header, one ``sendto`` to the worker's loopback port; and as
  :mod:`cranesense.stream.workers` does it, with the kernel's arrival stamp read (``recvmsg``)
  and sent before the datagram; both timed against a bare ``recv`` loop (the raw receive rate)
  on the same data;
* ``SO_REUSEPORT``: N sockets on one port, the kernel picking one per sender address and port;
  counted: how the cranes spread when each sends from its own socket, and when all share one
  (the emulator, or a plant gateway).

Run: ``PYTHONPATH=src python benchmarks/bench_dispatch.py [--datagrams 5000] [--cranes 50]``.
"""

from __future__ import annotations

import argparse
import socket
import time
from collections import Counter

from cranesense.stream import protocol as proto
from cranesense.stream.service import FORWARD_STAMP
from cranesense.stream.sockets import ANCILLARY_SIZE, arrival_time, stamp_arrivals
from cranesense.stream.sockets import grow_receive_buffer as _grow_receive_buffer
from cranesense.stream.workers import CRANE_ID, pick_worker


def _sample(cid: int, seq: int) -> bytes:
    values = {c.name: 1.0 for c in proto.CHANNELS}
    return proto.encode_sample(proto.Sample(cid, seq, seq / 100.0, values))


def _fill(sock: socket.socket, datagrams: list[bytes]) -> None:
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for d in datagrams:
        out.sendto(d, sock.getsockname())
    out.close()


def dispatch_rates(n: int, cranes: int, workers: int = 2) -> dict[str, float]:
    """Datagrams per second: a bare recv loop, recv + crane id + sendto a worker, and the
    same with the arrival stamp read and forwarded (``stamped``)."""
    datagrams = [_sample(1 + k % cranes, k) for k in range(n)]
    sinks = []
    for _ in range(workers):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        _grow_receive_buffer(s, 32 << 20)
        sinks.append(s.getsockname())
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    _grow_receive_buffer(rx, 32 << 20)
    rx.setblocking(False)
    fwd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out: dict[str, float] = {}
    stamped = stamp_arrivals(rx)
    time.sleep(0.2)  # the kernel's deferred switch to arrival stamps
    pack = FORWARD_STAMP.pack
    for mode in ("recv", "dispatch", "stamped"):
        _fill(rx, datagrams)
        got = 0
        t0 = time.perf_counter()
        while True:
            try:
                if mode == "stamped":
                    d, anc, _, _ = rx.recvmsg(proto.MAX_DATAGRAM + 1, ANCILLARY_SIZE)
                else:
                    d = rx.recv(proto.MAX_DATAGRAM + 1)
            except BlockingIOError:
                break
            got += 1
            if mode == "dispatch":
                cid = int.from_bytes(d[CRANE_ID], "little")
                fwd.sendto(d, sinks[pick_worker(cid, workers)])
            elif mode == "stamped":
                cid = int.from_bytes(d[CRANE_ID], "little")
                stamp = arrival_time(anc) if stamped else None
                fwd.sendto(
                    pack(t0 if stamp is None else stamp) + d, sinks[pick_worker(cid, workers)]
                )
        dt = time.perf_counter() - t0
        out[mode] = got / dt
        out[f"{mode}_received"] = got
    return out


def reuseport_spread(cranes: int, workers: int = 2, own_socket: bool = True) -> list[int]:
    """Cranes per socket of an ``SO_REUSEPORT`` group (each crane sends one datagram)."""
    group = []
    port = 0
    for _ in range(workers):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        s.bind(("127.0.0.1", port))
        port = s.getsockname()[1]
        s.setblocking(False)
        group.append(s)
    shared = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for cid in range(1, cranes + 1):
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if own_socket else shared
        tx.sendto(_sample(cid, 0), ("127.0.0.1", port))
        if own_socket:
            tx.close()
    time.sleep(0.05)
    where: Counter[int] = Counter()
    for k, s in enumerate(group):
        while True:
            try:
                s.recv(proto.MAX_DATAGRAM + 1)
            except BlockingIOError:
                break
            where[k] += 1
    return [where[k] for k in range(workers)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--datagrams", type=int, default=5000)
    ap.add_argument("--cranes", type=int, default=50)
    a = ap.parse_args()
    r = dispatch_rates(a.datagrams, a.cranes)
    print(
        f"bare recv: {r['recv']:,.0f} datagrams/s ({1e6 / r['recv']:.1f} us each, "
        f"{r['recv_received']:.0f} read); recv + dispatch: {r['dispatch']:,.0f} datagrams/s "
        f"({1e6 / r['dispatch']:.1f} us each, {r['dispatch_received']:.0f} read); with the "
        f"arrival stamp read and forwarded: {r['stamped']:,.0f} datagrams/s "
        f"({1e6 / r['stamped']:.1f} us each, {r['stamped_received']:.0f} read)"
    )
    for k in (4, a.cranes):
        print(
            f"SO_REUSEPORT, {k} cranes each from its own socket: {reuseport_spread(k)}; "
            f"all from one socket: {reuseport_spread(k, own_socket=False)}"
        )


if __name__ == "__main__":
    main()
