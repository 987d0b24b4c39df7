"""A worker pool in this process: datagrams the kernel dropped at a full socket of the port are
counted once, by whichever process holds that socket, whichever way the cranes are steered."""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import socket
import sys
import time

import pytest

from cranesense.fusion.gap_estimator import RailGapEstimator
from cranesense.spec import load_crane
from cranesense.store.process import StoreProcess
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS, ServiceConfig
from cranesense.stream.sockets import bind_udp, receive_drops
from cranesense.stream.workers import WorkerPool
from tests.service_process import get

LOOPBACK = "127.0.0.1"
BURST = 400


def build():
    """A worker's rail-gap estimator (light: no network to load)."""
    crane = load_crane("hydropower-150t")
    return RailGapEstimator(crane), crane, None


def counts_of(base: str) -> tuple[int, int, dict, dict]:
    health = json.loads(get(base + "/health"))
    return health["accepted"], sum(health["rejected"].values()), health["dropped"], health


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_MEMINFO: Linux")
@pytest.mark.parametrize("steering", ["kernel", "dispatcher"])
def test_a_stopped_workers_lost_datagrams_are_counted_once(tmp_path, steering):
    # worker 0 stopped (SIGSTOP) while a burst for its crane comes to a small buffer: the
    # kernel drops what its socket cannot hold (the parent's share of the port, or the
    # worker's own socket behind the dispatcher) and the pool's /health and /metrics count
    # them once, so that sent = accepted + rejected + dropped
    probe = bind_udp((LOOPBACK, 0), 4096)
    told = receive_drops(probe) is not None
    probe.close()
    if not told:
        pytest.skip("this kernel does not count a socket's drops")
    # crane 2 goes to worker 0 (2 % 2) either way
    values = {c.name: 0.5 * (c.low + c.high) for c in proto.CHANNELS}
    payload = proto.sample_payload(values)
    burst = [proto.frame_sample(2, k, 1.8e9 + 0.01 * k, payload) for k in range(BURST)]
    store = StoreProcess(
        tmp_path / "pool.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS)
    )
    config = ServiceConfig(
        listen=(LOOPBACK, 0), http=(LOOPBACK, 0), receive_buffer=4096, stale_periods=1e3
    )

    async def main():
        pool = WorkerPool(build, store, config, 2, steering=steering)
        await pool.start()
        try:
            assert pool.steering == steering
            base = f"http://{LOOPBACK}:{pool.http_address[1]}"
            first = (await asyncio.to_thread(counts_of, base))[2]
            assert first["socket_full"] == 0
            victim = pool.workers[0].process.pid
            os.kill(victim, signal.SIGSTOP)
            try:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                for d in burst:
                    sock.sendto(d, pool.listen_address)
                    if steering == "dispatcher":
                        await asyncio.sleep(0)  # the parent forwards as they come
                sock.close()
                await asyncio.sleep(0.3)
            finally:
                os.kill(victim, signal.SIGCONT)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                accepted, rejected, dropped, _ = await asyncio.to_thread(counts_of, base)
                if accepted + rejected + sum(dropped.values()) >= BURST:
                    break
                await asyncio.sleep(0.1)
            text = await asyncio.to_thread(get, base + "/metrics")
        finally:
            await pool.stop()
        return accepted, rejected, dropped, text

    try:
        accepted, rejected, dropped, text = asyncio.run(main())
    finally:
        store.close()
    assert 0 < dropped["socket_full"] < BURST
    assert accepted + rejected + sum(dropped.values()) == BURST
    shown = re.search(
        r'^cranesense_datagrams_dropped_total\{reason="socket_full"\} (\S+)$', text, re.M
    )
    assert shown is not None and float(shown.group(1)) == dropped["socket_full"]
