"""``cranesense serve --workers 2``: cranes spread over two worker processes behind one port,
one store, one HTTP API; a worker killed with SIGKILL under load is restarted."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
import urllib.request

import pytest

from cranesense.store.database import SQLiteStore
from tests.service_process import CLI, emulating, get, running_service

STALE = 0.3  # --stale-periods 30 at 100 Hz [s]


@pytest.fixture
def pool(tmp_path):
    with running_service(tmp_path, "--workers", "2", timeout=120) as running:
        yield running


@pytest.fixture(params=["kernel", "dispatcher"])
def steered_pool(tmp_path, request):
    args = ("--workers", "2", "--steering", request.param)
    with running_service(tmp_path, *args, timeout=120) as running:
        yield request.param, running


def cranes(base: str) -> dict[int, dict]:
    return {c["crane_id"]: c for c in json.loads(get(base + "/cranes"))}


def committed(base: str) -> float:
    text = get(base + "/metrics")
    return float(re.search(r"^cranesense_samples_committed (\S+)$", text, re.M).group(1))


def until(check, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = check()
        if got:
            return got
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def test_two_workers_judge_cranes_spread_over_both_one_api_one_store(pool):
    proc, udp, base, db = pool
    done = subprocess.run(
        [*CLI, "emulate", "calm", "--speed", "20", "--cranes", "4", "--to", f"127.0.0.1:{udp}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    until(lambda: committed(base) == 4004, 30, "every sample committed")
    health = json.loads(get(base + "/health"))
    assert health["sessions"] == 4
    workers = health["workers"]
    assert [w["cranes"] for w in workers] == [[2, 4], [1, 3]]  # crane id modulo 2
    # the emulator has ended: once its cranes have gone silent, a view that opens shows them
    # so in its first frame (the workers' cards are asked for as it opens)
    until(lambda: {c["verdict"] for c in cranes(base).values()} == {"UNKNOWN"}, 10, "silence")
    with urllib.request.urlopen(base + "/events", timeout=5) as events:
        line = next(x for x in events if x.startswith(b"data: "))
    first = json.loads(line[len(b"data: ") :])
    assert sorted(c["crane_id"] for c in first["cranes"]) == [1, 2, 3, 4]
    assert {c["verdict"] for c in first["cranes"]} == {"UNKNOWN"}
    assert len({w["pid"] for w in workers} | {proc.pid}) == 3
    seen = cranes(base)
    assert sorted(seen) == [1, 2, 3, 4]
    with SQLiteStore(db) as store:  # the parent's writer has every crane's verdicts
        for cid in seen:
            assert store.verdicts(cid)[0]["verdict"] == "SAFE"
    text = get(base + "/metrics")  # the workers' counters, added up
    assert re.search(r"^cranesense_datagrams_accepted_total 4004\.0$", text, re.M)
    assert re.search(r'^cranesense_verdicts_total\{verdict="SAFE"\} (\d+)', text, re.M)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "4004 samples" in out


def test_kill_minus_9_of_a_worker_under_load_unknown_restarted_nothing_committed_lost(pool):
    proc, udp, base, db = pool
    load = subprocess.Popen(
        [
            *CLI,
            "emulate",
            "plant",
            "--cranes",
            "4",
            "--duration",
            "120",
            "--to",
            f"127.0.0.1:{udp}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        judged = lambda cids: all(  # noqa: E731
            cranes(base).get(c, {}).get("verdict", "UNKNOWN") != "UNKNOWN" for c in cids
        )
        until(lambda: judged([1, 2, 3, 4]), 90, "every crane judged")
        victim = json.loads(get(base + "/health"))["workers"][0]
        assert victim["cranes"] == [2, 4]
        # seconds of data in the victim's counters before it dies
        until(lambda: json.loads(get(base + "/health"))["accepted"] > 2000, 30, "data flowing")
        before = committed(base)
        os.kill(victim["pid"], signal.SIGKILL)
        killed = time.monotonic()
        until(
            lambda: all(cranes(base)[c]["verdict"] == "UNKNOWN" for c in (2, 4)),
            STALE,
            "the dead worker's cranes UNKNOWN within the stale bound",
        )
        assert time.monotonic() - killed < STALE
        assert judged([1, 3])  # the other worker's cranes are still judged
        restarted = until(
            lambda: [
                w
                for w in json.loads(get(base + "/health"))["workers"]
                if w["index"] == 0 and w["alive"] and w["restarts"] == 1
            ],
            90,
            "the worker restarted",
        )
        assert restarted[0]["pid"] != victim["pid"]
        until(lambda: judged([2, 4]), 30, "its cranes judged again")
        # /health counts since the start as /metrics does, the dead worker's count kept: the
        # two read a moment apart differ by less than half a second of the load (400 a second)
        health = json.loads(get(base + "/health"))["accepted"]
        metrics = get(base + "/metrics")
        counted = float(re.search(r"^cranesense_datagrams_accepted_total (\S+)$", metrics, re.M)[1])
        assert abs(health - counted) < 200, (health, counted)
    finally:
        load.kill()
        load.wait(10)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    with SQLiteStore(db) as store:
        assert store.count("samples") >= before
        assert [e["detail"]["worker"] for e in store.events("worker_lost")] == [0]
        reasons = [v for v in store.verdicts(2) if v["verdict"] == "UNKNOWN"]
        assert any("worker 0 stopped" in str(v["reasons"]) for v in reasons)


def test_a_held_up_parent_does_not_make_its_workers_cranes_look_silent(steered_pool):
    # the parent stopped for three stale bounds while both cranes send on. With a dispatcher
    # their datagrams wait in the parent's socket, which the workers see, so neither is
    # reported stale (and loses its model state) and found fresh again, and the verdicts of
    # what waited are as late as they were; steered by the kernel, the workers read their
    # shares of the port and are not held up at all. Each crane goes stale once, after its
    # last sample.
    steering, (proc, udp, base, db) = steered_pool
    assert json.loads(get(base + "/health"))["steering"] == steering  # not fallen back
    with emulating(udp, "plant", "--cranes", "2", "--duration", "60") as load:
        until(
            lambda: all(
                cranes(base).get(c, {}).get("verdict", "UNKNOWN") != "UNKNOWN" for c in (1, 2)
            ),
            90,
            "both cranes judged",
        )
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            time.sleep(3 * STALE)
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        held = committed(base)
        until(lambda: committed(base) > held + 100, 30, "the cranes judged again")
        load.kill()
    waited = [w["latency"]["max"] for w in json.loads(get(base + "/health"))["workers"]]
    if steering == "dispatcher":
        # what waited in the parent's socket is timed from its arrival there
        assert max(waited) >= 2 * STALE
    else:
        assert max(waited) < 2 * STALE
    until(
        lambda: all(cranes(base)[c]["verdict"] == "UNKNOWN" for c in (1, 2)),
        30,
        "both cranes stale once their samples stop",
    )
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    with SQLiteStore(db) as store:
        flips = sorted(
            (e["kind"], e["source"]) for e in store.events() if e["kind"] in ("stale", "fresh")
        )
    assert flips == [("stale", 1), ("stale", 2)]
