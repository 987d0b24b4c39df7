"""The service's receive path: a burst drained and batch-decoded counts as the scalar decoder."""

from __future__ import annotations

import asyncio
import socket
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from cranesense.fusion.gap_estimator import RailGapEstimator
from cranesense.store.database import SQLiteStore
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS, CraneService, ServiceConfig
from cranesense.stream.sockets import bind_udp
from tests.stream.test_protocol_batch import KEY, datagrams

LOOPBACK = "127.0.0.1"


async def started(tmp_path, crane, key=None):
    """A rail-gap service on a free loopback port (no HTTP, never stale) and its store."""
    store = SQLiteStore(
        tmp_path / "svc.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS)
    )
    service = CraneService(
        RailGapEstimator(crane),
        crane,
        store,
        ServiceConfig(listen=(LOOPBACK, 0), http=None, key=key, stale_periods=1e3),
    )
    await service.start()
    return service, store


async def all_counted(service, n: int, timeout: float = 20.0) -> None:
    """Wait until ``n`` datagrams are accepted or rejected (or ``timeout`` seconds pass)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while service.accepted + sum(service.rejections.values()) < n and loop.time() < deadline:
        await asyncio.sleep(0.02)


@pytest.mark.parametrize("key", [None, KEY])
def test_a_burst_is_counted_as_the_scalar_decoder_counts_it(tmp_path, crane, key):
    data = datagrams(np.random.default_rng(5), 400, key)
    expected: Counter[str] = Counter()
    valid = 0
    for msg in (proto.decode(d, key) for d in data):
        if isinstance(msg, proto.Rejected):
            expected[msg.reason.value] += 1
        elif isinstance(msg, proto.Sample):
            valid += 1
        else:
            expected["unexpected_type"] += 1

    async def main():
        service, store = await started(tmp_path, crane, key)
        loop = asyncio.get_running_loop()
        raw, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, remote_addr=service.listen_address
        )
        for d in data:  # one burst: the reader finds many waiting and drains them together
            raw.sendto(d)
        await all_counted(service, len(data))
        raw.close()
        got = (service.accepted, dict(service.rejections))
        await service.stop()
        store.close()
        return got

    accepted, rejections = asyncio.run(main())
    assert accepted == valid >= 400
    assert rejections == dict(expected)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel arrival stamps: Linux")
def test_a_datagram_that_waited_in_the_socket_is_timed_from_its_arrival(tmp_path, crane):
    # while the loop is held up (a long batch), samples wait in the socket: their latency
    # must count that wait, not start when they are finally read
    hold = 0.15
    data = datagrams(np.random.default_rng(8), 40, None)

    async def main():
        service, store = await started(tmp_path, crane)
        # the kernel turns arrival stamping on a moment after the option is set (a deferred
        # switch when no other socket had it): datagrams before then are stamped when read
        await asyncio.sleep(0.5)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for d in data:
            sock.sendto(d, service.listen_address)
        time.sleep(hold)  # the loop is held: nothing is read yet
        await all_counted(service, len(data))
        await asyncio.sleep(0.05)
        sock.close()
        latencies = list(service._latencies)
        sessions = list(service.sessions.values())
        await service.stop()
        store.close()
        return latencies, sessions

    latencies, sessions = asyncio.run(main())
    assert latencies, "no verdict was issued"
    # every verdict counts the hold, and no more than the test's own run (no stamp from the future)
    assert min(latencies) >= hold - 0.01
    assert max(latencies) < hold + 10.0
    assert all(s.received <= time.monotonic() for s in sessions)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux socket options")
def test_the_receive_buffer_is_what_was_asked_for_where_permitted():
    # the kernel doubles what it grants (its own bookkeeping); beyond net.core.rmem_max only
    # with CAP_NET_ADMIN (SO_RCVBUFFORCE), else capped there
    asked = 6 << 20
    sock = bind_udp((LOOPBACK, 0), asked)
    try:
        got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        sock.close()
    cap = int(Path("/proc/sys/net/core/rmem_max").read_text())
    status = Path("/proc/self/status").read_text()
    effective = int(next(r for r in status.splitlines() if r.startswith("CapEff:")).split()[1], 16)
    if effective & (1 << 12):  # CAP_NET_ADMIN
        assert got == 2 * asked
    else:
        assert got == 2 * min(asked, cap)
