"""The parts of ``serve --workers`` that need no process: the worker count, the crane's worker,
the worker's store, the sum of the workers' metrics."""

from __future__ import annotations

import asyncio
import multiprocessing
import socket
import time
from collections import Counter

import pytest

from cranesense.store.database import EventRow, SampleRow, VerdictRow
from cranesense.store.process import StoreProcess
from cranesense.stream import protocol as proto
from cranesense.stream.service import ServiceConfig
from cranesense.stream.sockets import bind_steered
from cranesense.stream.workers import (
    CRANE_ID,
    RemoteStore,
    WorkerPool,
    _parse_metrics,
    default_workers,
    pick_worker,
    read_message,
)


def test_one_worker_per_core_leaving_one_for_the_store_above_two():
    assert [default_workers(n) for n in (1, 2, 3, 4, 16)] == [1, 2, 2, 3, 15]


def test_a_crane_always_goes_to_the_same_worker_read_from_the_header():
    data = proto.encode_sample(proto.Sample(70_001, 5, 1.0, {"wind_speed": 3.0}))
    cid = int.from_bytes(data[CRANE_ID], "little")
    assert cid == 70_001
    assert {pick_worker(cid, 3) for _ in range(5)} == {70_001 % 3}
    assert sorted({pick_worker(c, 2) for c in range(1, 5)}) == [0, 1]


def test_the_kernel_steers_each_crane_to_the_share_of_its_id_from_any_sender():
    shares = bind_steered(("127.0.0.1", 0), 1 << 20, 3, CRANE_ID.start)
    if shares is None:
        pytest.skip("no SO_REUSEPORT programs on this system")
    port = shares[0].getsockname()[1]
    ids = [1, 2, 3, 4, 5, 300, 70_001, 2**31 + 5, 2**32 - 1]
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        for k, cid in enumerate(ids):  # from two sender sockets: the port does not matter
            data = proto.encode_sample(proto.Sample(cid, 1, 1.0, {"wind_speed": 3.0}))
            senders[k % 2].sendto(data, ("127.0.0.1", port))
        senders[0].sendto(b"short", ("127.0.0.1", port))  # no id in it: the first share
        got: list[list] = [[] for _ in shares]
        deadline = time.monotonic() + 5
        while sum(map(len, got)) < len(ids) + 1 and time.monotonic() < deadline:
            for share, seen in zip(shares, got, strict=True):
                try:
                    data = share.recv(2048)
                except BlockingIOError:
                    continue
                seen.append(int.from_bytes(data[CRANE_ID], "little") if len(data) > 8 else data)
        assert got == [
            [c for c in ids if c % 3 == 0] + [b"short"],
            [c for c in ids if c % 3 == 1],
            [c for c in ids if c % 3 == 2],
        ]
        with pytest.raises(OSError):  # a second service on the port is refused, not joined
            bind_steered(("127.0.0.1", port), 1 << 20, 2, CRANE_ID.start)
    finally:
        for s in (*shares, *senders):
            s.close()


def test_the_worker_store_hands_every_row_to_the_parent_before_returning():
    receive, send = multiprocessing.Pipe(duplex=False)
    store = RemoteStore(send)
    rows = [SampleRow(1, k, k / 100, 0.0, {"wind_speed": 1.0}) for k in range(3)]
    store.add_samples(rows)
    store.add_samples([SampleRow(2, 0, 0.0, 0.0, {}), SampleRow(1, 3, 0.03, 0.0, {})])
    store.add_event(EventRow(0.0, 1, "stale", {}))
    store.close()  # a kill now: what was sent is still in the pipe for the parent
    got = [read_message(receive.recv_bytes()) for _ in range(5)]
    assert got[0] == ("cranes", [1])  # each crane once, before its first rows
    assert got[1] == ("samples", rows)
    assert all(isinstance(r, SampleRow) for r in got[1][1])
    assert got[2] == ("cranes", [2])
    assert [r.source for r in got[3][1]] == [2, 1]
    assert got[4] == ("events", [EventRow(0.0, 1, "stale", {})])
    assert store.committed["samples"] == 5


def test_the_parent_forwards_a_workers_rows_to_the_writer_as_they_came(tmp_path):
    receive, send = multiprocessing.Pipe(duplex=False)
    worker = RemoteStore(send)
    rows = [SampleRow(7, k, k / 100, 1.0, {"wind_speed": float(k)}) for k in range(4)]
    worker.add_samples(rows)
    worker.add_verdicts([VerdictRow(7, 0.04, "SAFE", (), 1, {"n_min": 0.5}, ())])
    worker.close()
    with StoreProcess(tmp_path / "db.sqlite", ["wind_speed"], ["n_min"]) as writer:
        assert read_message(receive.recv_bytes()) == ("cranes", [7])
        for _ in range(2):  # the bytes as they came, without unpickling them here
            data = receive.recv_bytes()
            writer.add_pickled(memoryview(data)[1:])
        writer.flush()
        assert writer.committed["samples"] == 4 and writer.committed["verdicts"] == 1
        stored = writer.samples(7)
        verdicts = writer.verdicts(7)
    assert [r["sequence"] for r in stored] == [0, 1, 2, 3]
    assert [r["wind_speed"] for r in stored] == [0.0, 1.0, 2.0, 3.0]
    assert verdicts[0]["verdict"] == "SAFE"


class _Rows:
    def __init__(self) -> None:
        self.verdicts: list[VerdictRow] = []
        self.events: list[EventRow] = []

    def add_verdicts(self, rows) -> None:
        self.verdicts.extend(rows)

    def add_event(self, row) -> None:
        self.events.append(row)


class _Exited:
    sentinel, exitcode = -1, -9


def test_a_crane_first_read_after_its_worker_died_is_shown_unknown_too():
    rows = _Rows()
    pool = WorkerPool(lambda: None, rows, ServiceConfig(), 2)
    pool._loop = type("Loop", (), {"remove_reader": lambda self, fd: None})()
    w = pool.workers[1]
    w.process, w.alive = _Exited(), True
    pool._new_cranes(w, [1, 3])
    assert w.cranes == {1, 3} and rows.verdicts == []  # alive: its own verdicts follow
    pool._died(w)  # not serving: no restart is scheduled
    assert sorted(v.source for v in rows.verdicts) == [1, 3]
    pool._new_cranes(w, [3, 5])  # crane 5's first rows were still in the pipe
    assert sorted(v.source for v in rows.verdicts) == [1, 3, 5]
    assert all(v.verdict == "UNKNOWN" and "worker 1 stopped" in v.reasons[0] for v in rows.verdicts)
    assert sorted(w.cards) == [1, 3, 5]
    assert {c["verdict"] for c in w.cards.values()} == {"UNKNOWN"}
    assert [e.kind for e in rows.events] == ["worker_lost"]


def test_metrics_are_read_per_series_without_creation_times():
    text = (
        "# TYPE cranesense_verdicts counter\n"
        'cranesense_verdicts_total{verdict="SAFE"} 7.0\n'
        'cranesense_verdicts_created{verdict="SAFE"} 1.7e9\n'
        "cranesense_sessions 2.0\n"
    )
    got = _parse_metrics(text)
    assert got == {
        ("cranesense_verdicts_total", (("verdict", "SAFE"),)): 7.0,
        ("cranesense_sessions", ()): 2.0,
    }


def test_the_parent_asks_for_its_workers_cards_only_while_someone_looks():
    # a worker's cards are a JSON document of all its cranes, built on its verdict path
    pool = WorkerPool(lambda: None, None, ServiceConfig(), 2)
    asked: Counter[str] = Counter()

    async def refresh(w, what="/snapshot"):
        asked[what] += 1

    pool._refresh = refresh  # type: ignore[method-assign]

    async def run(seconds: float) -> None:
        task = asyncio.create_task(pool._poll_workers())
        await asyncio.sleep(seconds)
        task.cancel()

    asyncio.run(run(2.5))
    assert asked["/snapshot"] == 0  # nobody looked
    # the counters, once a second from each worker
    assert asked["/metrics"] in (2, 4)
    asked.clear()
    pool.snapshot()  # a view reads the cards: kept fresh for as long as it looks
    asyncio.run(run(0.55))
    assert asked["/snapshot"] >= 2 and asked["/snapshot"] % 2 == 0
