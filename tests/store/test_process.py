"""The store's writer in a process of its own: round trip, commits, one-line errors, crashes."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from cranesense.store.database import EventRow, SampleRow, StoreError, VerdictRow
from cranesense.store.process import StoreProcess


def _samples(n: int, start: int = 0) -> list[SampleRow]:
    return [
        SampleRow(7, i, 100.0 + i / 100, time.time(), {"a": float(i), "b": -0.5 * i})
        for i in range(start, start + n)
    ]


def test_rows_round_trip_through_the_child_and_count_once_committed(tmp_path):
    with StoreProcess(tmp_path / "s.db", ["a", "b"], ["v"], station="st-1") as store:
        assert store.station == "st-1"
        assert store.committed == {"samples": 0, "verdicts": 0, "events": 0}
        store.add_samples(_samples(2500))
        store.add_verdicts([VerdictRow(7, 5.0, "WARNING", ("x", "y"), 3, {"v": 1.5}, ["why"])])
        store.add_event(EventRow(6.0, 7, "fresh", {"n": 1}))
        store.flush()
        assert store.committed == {"samples": 2500, "verdicts": 1, "events": 1}
        # reads go to a store in this process, beside the child's writer
        rows = store.samples(7)
        assert len(rows) == 2500
        assert rows[-1]["a"] == pytest.approx(2499.0, abs=1e-9)
        assert rows[-1]["b"] == pytest.approx(-1249.5, abs=1e-9)
        (v,) = store.verdicts(7)
        assert (v["verdict"], v["criteria"], v["model_version"]) == ("WARNING", "x,y", 3)
        assert [e["kind"] for e in store.events()] == ["fresh"]
    assert store.proc.returncode == 0
    with pytest.raises(StoreError, match="closed"):
        store.add_event(EventRow(7.0, 7, "late", {}))


def test_what_stops_the_store_opening_is_one_line(tmp_path):
    bad = tmp_path / "not-a-db"
    bad.write_bytes(b"\x00garbage" * 1000)
    with pytest.raises(StoreError) as err:
        StoreProcess(bad, ["a"])
    assert str(bad) in str(err.value)
    assert "\n" not in str(err.value)
    with pytest.raises(StoreError, match="give a SQLite file"):
        StoreProcess("mysql://nowhere/db")


def test_a_signal_to_the_group_does_not_stop_the_writer(tmp_path):
    with StoreProcess(tmp_path / "s.db", ["a", "b"]) as store:
        os.kill(store.proc.pid, signal.SIGINT)
        os.kill(store.proc.pid, signal.SIGTERM)
        store.add_samples(_samples(10))
        store.flush()
        assert store.committed["samples"] == 10
        assert store.proc.poll() is None


def test_a_dead_writer_is_an_error_not_a_hang(tmp_path):
    store = StoreProcess(tmp_path / "s.db", ["a", "b"])
    store.proc.kill()
    store.proc.wait()
    deadline = time.monotonic() + 10
    with pytest.raises(StoreError, match="store process"):
        while time.monotonic() < deadline:  # the first sends may still fit the socket
            store.add_samples(_samples(100))
            time.sleep(0.01)
    store.close()


def test_kill_minus_9_of_the_service_loses_nothing_it_sent(tmp_path):
    db = tmp_path / "s.db"
    script = textwrap.dedent(
        f"""
        import os, signal, time
        from cranesense.store.database import SampleRow
        from cranesense.store.process import StoreProcess
        store = StoreProcess({str(db)!r}, ["a", "b"])
        for k in range(20):
            store.add_samples(
                [SampleRow(1, 500 * k + i, 0.0, 0.0, {{"a": 1.0, "b": 2.0}}) for i in range(500)]
            )
        print(store.proc.pid, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert run.returncode == -signal.SIGKILL
    child = int(run.stdout.split()[0])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and _running(child):
        time.sleep(0.05)
    assert not _running(child), "the writer outlived its service"
    with sqlite3.connect(db) as con:
        (n,) = con.execute("SELECT COUNT(*) FROM samples").fetchone()
    assert n == 10_000


def _running(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie that nobody reaped yet has ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_the_writer_yields_the_cores_to_the_service(tmp_path):
    from cranesense.store.process import CHILD_NICENESS

    with StoreProcess(tmp_path / "s.db", ["a", "b"]) as store:
        store.flush()  # the child has set its priority before it answers
        with open(f"/proc/{store.proc.pid}/stat") as f:
            niceness = int(f.read().rsplit(")", 1)[1].split()[16])
        assert niceness == min(19, os.nice(0) + CHILD_NICENESS)
