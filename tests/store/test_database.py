"""The SQLite store: round trips, WAL, migration, and what survives kill -9."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from cranesense.store.database import (
    SCHEMA_VERSION,
    EventRow,
    SampleRow,
    SQLiteStore,
    StoreError,
    VerdictRow,
)

COLS = ("wind_speed", "theta")


def test_round_trip_and_wal(tmp_path):
    path = tmp_path / "c.db"
    with SQLiteStore(path, COLS, ("wheel_load_FL",)) as store:
        store.add_samples(
            SampleRow(7, i, 100.0 + i, 100.5 + i, {"wind_speed": i * 1.5}) for i in range(5)
        )
        store.add_verdicts(
            [
                VerdictRow(
                    7,
                    101.0,
                    "DANGER",
                    ("lift_off",),
                    3,
                    {"wheel_load_FL": 0.0},
                    ("RR wheel lifted",),
                )
            ]
        )
        store.add_event(EventRow(102.0, 7, "stale", {"age": 0.5}))
        store.flush()
        assert store.committed == {"samples": 5, "verdicts": 1, "events": 1}
        rows = store.samples(7, 101.0, 103.0)
        assert [r["sequence"] for r in rows] == [1, 2, 3]
        assert rows[0]["wind_speed"] == 1.5 and rows[0]["theta"] is None
        v = store.verdicts(7)[0]
        assert (
            v["verdict"] == "DANGER" and v["criteria"] == "lift_off" and v["wheel_load_FL"] == 0.0
        )
        assert store.events("stale")[0]["detail"] == {"age": 0.5}
        assert store.samples(8) == []
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION


def test_rows_of_every_channel_set_round_trip_value_for_value(tmp_path):
    # a crane's sensors run at their own rates: its datagrams carry different channel sets,
    # in any order, some with channels the table lacks; each row lands once with its values
    cols = tuple(f"c{k}" for k in range(21))
    sets = [cols[:3], cols, (), ("c7", "not_a_column", "c2"), ("c20",)]
    n = 500
    with SQLiteStore(tmp_path / "m.db", cols, cols[:3], batch_size=10 * n) as store:
        store.add_samples(
            SampleRow(2, i, 10.0 + i, 11.0 + i, {c: i + k / 8 for k, c in enumerate(sets[i % 5])})
            for i in range(n)
        )
        store.add_verdicts(
            VerdictRow(
                2,
                10.0 + i,
                "SAFE" if i % 3 else "WARNING",
                ("gust", "brake") if i % 3 == 0 else (),
                1,
                {"c1": -i} if i % 2 else {"c0": i, "c1": None, "elsewhere": 1.0},
                ('wind "gusts" 30 m/s',) if i % 2 else (),
            )
            for i in range(n)
        )
        store.flush()
        assert store.committed["samples"] == n and store.committed["verdicts"] == n
        rows = store.samples(2)
        verdicts = store.verdicts(2)
    assert [r["sequence"] for r in rows] == list(range(n))
    for r in rows:
        i = r["sequence"]
        given = {c: i + k / 8 for k, c in enumerate(sets[i % 5])}
        assert {c: r[c] for c in cols} == {c: given.get(c) for c in cols}
    assert [v["time"] for v in verdicts] == [10.0 + i for i in range(n)]
    assert [v["c1"] for v in verdicts] == [-i if i % 2 else None for i in range(n)]
    assert [v["c0"] for v in verdicts] == [None if i % 2 else i for i in range(n)]
    assert [v["criteria"] for v in verdicts[:3]] == ["gust,brake", "", ""]
    assert json.loads(verdicts[1]["reasons"]) == ['wind "gusts" 30 m/s']
    assert json.loads(verdicts[0]["reasons"]) == []


def test_many_handovers_in_one_commit_land_whole_and_in_order(tmp_path):
    # the service hands the store a few rows at a time: one commit merges their blocks
    path = tmp_path / "h.db"
    with SQLiteStore(path, COLS, (), commit_interval=5.0, batch_size=100_000) as store:
        for t in range(50):
            store.add_samples(
                SampleRow(c, t, 10.0 + t, 10.0, {"theta": c + t / 100}) for c in (4, 2, 9)
            )
        store.flush()
        assert store.committed["samples"] == 150
    db = sqlite3.connect(path)
    for c in (4, 2, 9):
        rows = db.execute(
            "SELECT sequence, theta FROM samples WHERE source = ? ORDER BY rowid", (c,)
        ).fetchall()
        assert rows == [(t, c + t / 100) for t in range(50)]


def test_a_station_name_goes_into_the_rows_as_written(tmp_path):
    with SQLiteStore(tmp_path / "s.db", COLS, ("wheel_load_FL",), station="dam-3.east_1") as store:
        store.add_samples([SampleRow(1, 0, 1.0, 1.0, {"theta": 0.1})])
        store.add_verdicts([VerdictRow(1, 1.0, "SAFE", (), 1, {"wheel_load_FL": 5.0})])
        store.flush()
        assert store.samples(1, station="dam-3.east_1")[0]["theta"] == 0.1
        assert store.fleet()[0]["station"] == "dam-3.east_1"


def test_a_fleets_interleaved_batch_lands_whole_each_cranes_rows_in_arrival_order(tmp_path):
    # the writer groups a batch by crane before inserting: nothing may be lost, and a crane's
    # rows of one channel set keep their order (the copy to PostgreSQL reads rowid order)
    path = tmp_path / "f.db"
    cranes, ticks = (5, 3, 9, 1), 40
    with SQLiteStore(path, COLS, ("wheel_load_FL",), batch_size=10_000) as store:
        store.add_samples(
            SampleRow(c, t, 50.0 + 0.01 * t, 50.0, {"wind_speed": c + t / 100})
            for t in range(ticks)
            for c in cranes
        )
        store.add_verdicts(
            VerdictRow(c, 50.0 + 0.02 * t, "SAFE", (), 1, {"wheel_load_FL": -t})
            for t in range(ticks // 2)
            for c in cranes
        )
        store.flush()
        assert store.committed["samples"] == len(cranes) * ticks
    db = sqlite3.connect(path)
    for c in cranes:
        rows = db.execute(
            "SELECT sequence, wind_speed FROM samples WHERE source = ? ORDER BY rowid", (c,)
        ).fetchall()
        assert rows == [(t, c + t / 100) for t in range(ticks)]
        # one batch, one commit: the crane's rows went in one after the other
        first, last = db.execute(
            "SELECT min(rowid), max(rowid) FROM samples WHERE source = ?", (c,)
        ).fetchone()
        assert last - first + 1 == ticks
        loads = db.execute(
            "SELECT wheel_load_FL FROM verdicts WHERE source = ? ORDER BY rowid", (c,)
        ).fetchall()
        assert loads == [(-t,) for t in range(ticks // 2)]
    latest = dict(db.execute("SELECT source, time FROM crane_state").fetchall())
    assert latest == {c: 50.0 + 0.02 * (ticks // 2 - 1) for c in cranes}


def test_migrates_a_version_1_file_and_adds_columns(tmp_path):
    path = tmp_path / "old.db"
    db = sqlite3.connect(path)
    db.execute(
        "CREATE TABLE samples (source INTEGER NOT NULL, sequence INTEGER NOT NULL, "
        "sensor_time REAL NOT NULL, received_time REAL NOT NULL, wind_speed REAL)"
    )
    db.execute(
        "CREATE TABLE verdicts (source INTEGER NOT NULL, time REAL NOT NULL, "
        "verdict TEXT NOT NULL, criteria TEXT NOT NULL, model_version INTEGER NOT NULL)"
    )
    db.execute(
        "CREATE TABLE events (time REAL NOT NULL, source INTEGER, kind TEXT NOT NULL, "
        "detail TEXT NOT NULL)"
    )
    db.execute("INSERT INTO verdicts VALUES (1, 5.0, 'SAFE', '', 0)")
    db.execute("PRAGMA user_version = 1")
    db.commit()
    db.close()
    with SQLiteStore(path, COLS) as store:
        store.add_samples([SampleRow(1, 0, 1.0, 1.0, {"theta": 0.1})])
        store.flush()
        old = store.verdicts(1)[0]
        assert old["reasons"] == "[]"  # the new column, filled for old rows
        assert store.samples(1)[0]["theta"] == pytest.approx(0.1)


def test_refuses_a_newer_schema_and_garbage(tmp_path):
    newer = tmp_path / "new.db"
    db = sqlite3.connect(newer)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 5}")
    db.close()
    with pytest.raises(StoreError, match="newer"):
        SQLiteStore(newer)
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match=r"junk\.db"):
        SQLiteStore(junk)


def test_invalid_column_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="column"):
        SQLiteStore(tmp_path / "x.db", ("ok", "bad name; DROP TABLE samples"))


WRITER = textwrap.dedent(
    """
    import sys, time
    from cranesense.store.database import SQLiteStore, SampleRow
    store = SQLiteStore(sys.argv[1], ("wind_speed",), commit_interval=0.02)
    i = 0
    while True:
        store.add_samples(SampleRow(1, i + k, float(i + k), 0.0, {"wind_speed": 1.0})
                          for k in range(50))
        i += 50
        print(store.committed["samples"], flush=True)
        time.sleep(0.002)
    """
)


def test_kill_minus_9_loses_nothing_counted_as_committed(tmp_path):
    path = tmp_path / "crash.db"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        last = 0
        deadline = time.monotonic() + 30
        while last < 5000 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if line:
                last = int(line)
        assert last >= 5000, "the writer did not get going"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    with SQLiteStore(path, ("wind_speed",)) as store:
        on_disk = store.count("samples")
    assert on_disk >= last


def test_a_database_from_before_the_storm_criteria_opens_and_takes_their_values(tmp_path):
    from cranesense.stream import protocol as proto
    from cranesense.stream.service import VERDICT_COLUMNS

    old_columns = [c for c in VERDICT_COLUMNS if "brake_margin" not in c and "gust" not in c]
    old_channels = [c.name for c in proto.CHANNELS if c.id < 21]
    path = tmp_path / "before.db"
    with SQLiteStore(path, old_channels, old_columns) as store:
        store.add_verdicts([VerdictRow(1, 5.0, "SAFE", (), 0, {"wheel_load_FL": 1.0})])
        store.flush()
    channels = [c.name for c in proto.CHANNELS]
    with SQLiteStore(path, channels, VERDICT_COLUMNS) as store:
        values = {"brake_margin_trolley": float("inf"), "brake_margin_gantry": 0.8, "gust": 27.0}
        store.add_verdicts([VerdictRow(1, 6.0, "DANGER", ("runaway", "wind_limit"), 0, values)])
        store.add_samples([SampleRow(1, 0, 6.0, 6.0, {"trolley_brake": 1.0})])
        store.flush()
        old, new = store.verdicts(1)
        assert old["wheel_load_FL"] == 1.0 and old["brake_margin_trolley"] is None
        assert new["brake_margin_trolley"] == float("inf")  # unbounded, as judged
        assert new["gust"] == 27.0 and "runaway" in new["criteria"]
        assert store.samples(1)[0]["trolley_brake"] == 1.0
