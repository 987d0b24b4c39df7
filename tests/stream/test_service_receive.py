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
from prometheus_client import generate_latest

from cranesense.fusion.gap_estimator import RailGapEstimator
from cranesense.fusion.plant import plant_channels
from cranesense.spec import load_scenario
from cranesense.store.database import SQLiteStore
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator
from cranesense.stream.service import (
    DRAIN,
    FORWARD_STAMP,
    VERDICT_COLUMNS,
    CraneService,
    ServiceConfig,
)
from cranesense.stream.sockets import bind_udp, receive_drops
from tests.stream.test_protocol_batch import KEY, datagrams

LOOPBACK = "127.0.0.1"


async def started(
    tmp_path, crane, key=None, stale_periods=1e3, dispatcher=None, receive_buffer=8 << 20
):
    """A rail-gap service on a free loopback port (no HTTP, by default never stale) and its
    store; with ``dispatcher``, a worker taking stamped datagrams from that address."""
    store = SQLiteStore(
        tmp_path / "svc.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS)
    )
    service = CraneService(
        RailGapEstimator(crane),
        crane,
        store,
        ServiceConfig(
            listen=(LOOPBACK, 0),
            http=None,
            key=key,
            stale_periods=stale_periods,
            dispatcher=dispatcher,
            receive_buffer=receive_buffer,
        ),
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


def test_a_worker_times_datagrams_from_the_dispatchers_stamp_and_takes_no_others(tmp_path, crane):
    # a worker of `serve --workers` gets each datagram behind its arrival at the port: the
    # time it waited in the dispatcher counts in its latency; one sent to the worker's port
    # from elsewhere is refused, stamp or not
    waited = 0.3
    data = datagrams(np.random.default_rng(9), 40, None)

    async def main():
        dispatcher = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        dispatcher.bind((LOOPBACK, 0))
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        service, store = await started(tmp_path, crane, dispatcher=dispatcher.getsockname()[:2])
        arrived = time.time() - waited
        for d in data:
            other.sendto(FORWARD_STAMP.pack(arrived) + d, service.listen_address)
        await all_counted(service, len(data))
        refused = (service.accepted, dict(service.rejections))
        for d in data:
            dispatcher.sendto(FORWARD_STAMP.pack(arrived) + d, service.listen_address)
        await all_counted(service, 2 * len(data))
        await asyncio.sleep(0.05)
        latencies = list(service._latencies)
        for s in (dispatcher, other):
            s.close()
        await service.stop()
        store.close()
        return refused, latencies

    (accepted_from_other, rejections), latencies = asyncio.run(main())
    assert accepted_from_other == 0
    assert rejections == {"not_from_dispatcher": len(data)}
    assert latencies, "no verdict was issued"
    # every verdict counts the wait before the forwarding, and no more than the test's run
    assert min(latencies) >= waited - 0.01
    assert max(latencies) < waited + 10.0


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kernel arrival stamps: Linux")
def test_a_crane_whose_samples_wait_in_the_socket_has_not_gone_silent(tmp_path, crane):
    # the loop held up longer than the stale bound while crane 1 sends on, more samples than
    # one read takes (DRAIN): what waits in the socket shows it is not silent, so it must not
    # be reported stale (and lose its model state); crane 2, which stopped, must be
    scenario = plant_channels(load_scenario("calm").replace(duration=5.0))
    sent = {
        cid: [d for _, _, d in Emulator(scenario, crane_ids=[cid]).datagrams(1.8e9)]
        for cid in (1, 2)
    }
    waiting = 3 * DRAIN

    async def main():
        service, store = await started(tmp_path, crane, stale_periods=10)  # 0.1 s at 100 Hz
        limit = service.config.stale_after
        await asyncio.sleep(0.5)  # the kernel's deferred switch to arrival stamps
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for k in range(20):
            for cid in (1, 2):
                sock.sendto(sent[cid][k], service.listen_address)
            await asyncio.sleep(0.01)
        for d in sent[1][20 : 20 + waiting]:  # the loop is held meanwhile
            sock.sendto(d, service.listen_address)
            time.sleep(0.001)
        await all_counted(service, 40 + waiting)
        await asyncio.sleep(2 * limit)
        sock.close()
        stale = {cid: s.stale for cid, s in service.sessions.items()}
        await service.stop()
        store.close()
        return stale, limit

    stale, limit = asyncio.run(main())
    assert waiting * 0.001 > 2 * limit  # a hold long enough to make crane 1 look silent
    assert stale == {1: True, 2: True}  # both stopped in the end
    with SQLiteStore(tmp_path / "svc.db") as store:
        events = [(e["kind"], e["source"]) for e in store.events() if e["kind"] != "started"]
    # each went stale once: crane 2 during the hold or after, crane 1 only once its last sample
    # had been read (on a slow machine judging its backlog can take past the bound, so both
    # may be found in one pass); crane 1 never flipped to stale and back (no "fresh")
    assert sorted(e for e in events if e[0] in ("stale", "fresh")) == [("stale", 1), ("stale", 2)]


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


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_MEMINFO: Linux")
def test_datagrams_the_kernel_dropped_at_a_full_socket_are_counted(tmp_path, crane):
    # a small receive buffer and the loop held while a burst comes: what the kernel could
    # not keep is counted, so that sent = accepted + rejected + dropped, in /health and
    # /metrics alike
    data = datagrams(np.random.default_rng(3), 300, None)
    probe = bind_udp((LOOPBACK, 0), 4096)
    if receive_drops(probe) is None:
        probe.close()
        pytest.skip("this kernel does not count a socket's drops")
    probe.close()

    async def main():
        service, store = await started(tmp_path, crane, receive_buffer=4096)
        assert service.dropped == {"socket_full": 0}
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for d in data:  # no await: nothing is read meanwhile
            sock.sendto(d, service.listen_address)
        sock.close()
        # loopback delivery may finish in the kernel's own time: read until all are told
        for _ in range(1000):
            counted = service.accepted + sum(service.rejections.values())
            dropped = service.dropped["socket_full"]
            if counted + dropped >= len(data):
                break
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.05)
        text = generate_latest(service.metrics.registry).decode()
        counted = service.accepted + sum(service.rejections.values())
        dropped = service.dropped["socket_full"]
        # a second burst that nobody reads before the stop: the stop takes the last count
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for d in data:
            sock.sendto(d, service.listen_address)
        sock.close()
        await service.stop()
        store.close()
        return dropped, counted, text, service.dropped

    dropped, counted, text, after = asyncio.run(main())
    assert 0 < dropped < len(data)
    assert counted + dropped == len(data)
    assert f'cranesense_datagrams_dropped_total{{reason="socket_full"}} {float(dropped)!r}' in text
    # still readable once the socket is closed, the second burst's drops in it
    assert dropped + len(data) // 2 < after["socket_full"] < dropped + len(data)
