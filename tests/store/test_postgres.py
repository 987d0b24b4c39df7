"""The fleet database on a real PostgreSQL: round trips, one migration history with SQLite, the
natural keys, the spool across a server stop, kill -9, and the errors a user can make."""

from __future__ import annotations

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
from cranesense.store.open import open_store
from cranesense.store.postgres import PostgresStore, connect_options
from cranesense.store.schema import migrations

COLS = ("wind_speed", "theta")
DAY = 86400.0


def samples(n, start=1000.0, source=7, seq0=0):
    return [
        SampleRow(
            source,
            (seq0 + i) % 65536,
            start + 0.01 * i,
            start + 0.01 * i + 0.001,
            {"wind_speed": 0.5 * i},
        )
        for i in range(n)
    ]


def test_round_trip_station_partitions_and_fleet(pg_url, pg_server, tmp_path):
    with PostgresStore(pg_url, COLS, ("wheel_load_FL",), station="dam-a") as store:
        store.add_samples(samples(5, start=100.0))
        store.add_samples(samples(2, start=3 * DAY + 5.0))
        store.add_verdicts(
            [
                VerdictRow(7, 101.0, "SAFE", (), 3, {"wheel_load_FL": 80e3}),
                VerdictRow(
                    7, 102.0, "DANGER", ("lift_off",), 3, {"wheel_load_FL": 0.0}, ("RR lifted",)
                ),
            ]
        )
        store.add_event(EventRow(102.0, 7, "stale", {"age": 0.5}))
        store.add_event(EventRow(102.0, None, "start", {}))
        store.flush()
        assert store.committed == {"samples": 7, "verdicts": 2, "events": 2}
        rows = store.samples(7, 100.0, 100.025)
        assert [r["sequence"] for r in rows] == [0, 1, 2]
        assert rows[1]["wind_speed"] == 0.5 and rows[1]["theta"] is None
        assert {r["station"] for r in rows} == {"dam-a"}
        v = store.verdicts(7, station="dam-a")
        assert [x["verdict"] for x in v] == ["SAFE", "DANGER"]
        assert v[1]["criteria"] == "lift_off" and v[1]["reasons"] == '["RR lifted"]'
        assert store.events("stale")[0]["detail"] == {"age": 0.5}
        assert store.verdicts(7, station="dam-b") == []
        assert store.count("samples") == 7 and store.count("events", station="dam-b") == 0
        fleet = store.fleet()
        assert [(c["station"], c["source"], c["verdict"]) for c in fleet] == [
            ("dam-a", 7, "DANGER")
        ]
        assert fleet[0]["reasons"] == ["RR lifted"]
    parts = pg_server.psql(
        "SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid "
        "WHERE i.inhparent = 'samples'::regclass ORDER BY 1",
        pg_url.rsplit("/", 1)[1],
    ).split()
    assert parts == ["samples_d0", "samples_d3"]  # one partition per day with rows


def test_both_backends_share_one_schema(pg_url, pg_server, tmp_path):
    sqlite_path = tmp_path / "s.db"
    SQLiteStore(sqlite_path, COLS, ("wheel_load_FL",)).close()
    PostgresStore(pg_url, COLS, ("wheel_load_FL",)).close()
    lite = sqlite3.connect(sqlite_path)
    dbname = pg_url.rsplit("/", 1)[1]
    for table in ("samples", "verdicts", "events", "crane_state"):
        on_sqlite = {r[1] for r in lite.execute(f"PRAGMA table_info({table})")}
        on_pg = set(
            pg_server.psql(
                "SELECT column_name FROM information_schema.columns "
                f"WHERE table_schema = 'public' AND table_name = '{table}'",
                dbname,
            ).split()
        )
        assert on_sqlite == on_pg, table
        if table != "crane_state":
            assert "station" in on_pg
    assert lite.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert pg_server.psql("SELECT version FROM cranesense_schema", dbname).strip() == str(
        SCHEMA_VERSION
    )


def test_migrates_a_version_1_postgres_database(pg_url, pg_server):
    dbname = pg_url.rsplit("/", 1)[1]
    step1 = ";".join(migrations("postgres", ("wind_speed",), ())[0])
    pg_server.psql(
        f"{step1}; CREATE TABLE samples_old PARTITION OF samples FOR VALUES FROM (0) TO (86400);"
        "INSERT INTO samples VALUES (3, 1, 10.0, 10.5, 2.5);"
        "CREATE TABLE cranesense_schema (version INTEGER);"
        "INSERT INTO cranesense_schema VALUES (1)",
        dbname,
    )
    with PostgresStore(pg_url, COLS, ("wheel_load_FL",), station="s1") as store:
        old = store.samples(3)
        assert old == [
            {
                "source": 3,
                "sequence": 1,
                "sensor_time": 10.0,
                "received_time": 10.5,
                "wind_speed": 2.5,
                "station": "",
                "theta": None,
            }
        ]
        store.add_verdicts([VerdictRow(3, 11.0, "SAFE", reasons=("fine",))])
        store.flush()
        assert store.verdicts(3)[0]["reasons"] == '["fine"]'
    assert pg_server.psql("SELECT version FROM cranesense_schema", dbname).strip() == "3"
    pg_server.psql("UPDATE cranesense_schema SET version = 9", dbname)
    with pytest.raises(StoreError, match="newer"):
        PostgresStore(pg_url, COLS)


def test_the_natural_key_stores_a_row_once_and_keeps_wrapped_sequences(pg_url):
    with (
        PostgresStore(pg_url, COLS, station="a") as a,
        PostgresStore(pg_url, COLS, station="b") as b,
    ):
        batch = samples(100)
        a.add_samples(batch)
        a.add_samples(batch)  # re-sent (a spool drained twice)
        a.add_samples(batch[10:20])
        # the sender restarted: sequence numbers from 0 again, later sensor times
        a.add_samples(samples(100, start=2000.0))
        # the 16-bit sequence wrapped: the same numbers at new times are new rows
        a.add_samples(samples(10, start=3000.0, seq0=65530))
        b.add_samples(batch)  # another station, same crane id and times
        for store in (a, b):
            store.add_verdicts([VerdictRow(7, 1000.5, "SAFE")] * 2)
            store.add_event(EventRow(5.0, None, "start", {}))
            store.add_event(EventRow(5.0, None, "start", {}))
            store.flush()
        assert a.count("samples", station="a") == 210
        assert a.count("samples", station="b") == 100
        assert a.count("verdicts") == 2 and a.count("events") == 2
        seqs = [r["sequence"] for r in a.samples(7, 3000.0, 3001.0, station="a")]
        assert seqs == [65530, 65531, 65532, 65533, 65534, 65535, 0, 1, 2, 3]


def test_spools_while_the_server_is_stopped_and_drains_in_order(pg_url, pg_server, tmp_path):
    spool = tmp_path / "spool.db"
    store = PostgresStore(pg_url, COLS, station="s", spool=spool, retry_interval=0.1)
    try:
        store.add_samples(samples(500))
        store.flush()
        assert store.committed["samples"] == 500
        pg_server.stop()
        try:
            for k in range(1, 6):  # the service keeps handing rows over while the server is down
                store.add_samples(samples(500, start=1000.0 + 10 * k))
                store.add_verdicts([VerdictRow(7, 1000.0 + 10 * k, "WARNING")])
                store.flush()
            assert store.spooled == 2505
            assert not store.connected
            assert store.committed["samples"] == 500
        finally:
            pg_server.start()
        store.add_samples(samples(500, start=1100.0))  # behind the spooled rows
        store.drain(60.0)
        assert store.spooled == 0
        assert store.dropped == {"samples": 0, "verdicts": 0, "events": 0}
        rows = store.samples(7)
        times = [r["sensor_time"] for r in rows]
        assert len(rows) == 3500 and times == sorted(times)
        assert store.count("verdicts") == 5
    finally:
        store.close()


def test_a_full_spool_drops_counts_and_logs(pg_url, pg_server, tmp_path, caplog):
    store = PostgresStore(
        pg_url, COLS, station="s", spool=tmp_path / "small.db", spool_limit=150, retry_interval=30
    )
    try:
        pg_server.stop()
        try:
            store.add_samples(samples(100))
            store.flush()
            store.add_samples(samples(100, start=2000.0))  # over the limit: dropped
            store.flush()
        finally:
            pg_server.start()
        assert store.spooled == 100
        assert store.dropped["samples"] == 100
        assert "spool is full" in caplog.text
    finally:
        store.retry_interval = 0.1
        store._next_try = 0.0
        store.drain(60.0)
        store.close()


WRITER = textwrap.dedent(
    """
    import sys, time
    from cranesense.store.database import SampleRow
    from cranesense.store.postgres import PostgresStore
    store = PostgresStore(sys.argv[1], ("wind_speed",), station="k", spool=sys.argv[2],
                          commit_interval=0.02, retry_interval=0.2)
    i, t0 = 0, float(sys.argv[3])
    while True:
        store.add_samples(SampleRow(1, i + k, t0 + i + k, 0.0, {"wind_speed": 1.0})
                          for k in range(50))
        i += 50
        print(store.committed["samples"], store.spooled, flush=True)
        time.sleep(0.002)
    """
)


def _run_and_kill(url, spool, t0, until) -> tuple[int, int]:
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, url, str(spool), str(t0)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=os.environ.copy(),
    )
    try:
        last = (0, 0)
        deadline = time.monotonic() + 60
        while not until(*last) and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if line:
                last = tuple(map(int, line.split()))
        assert until(*last), f"the writer did not get going ({last})"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    return last


def test_kill_minus_9_loses_no_committed_or_spooled_row(pg_url, pg_server, tmp_path):
    spool = tmp_path / "k.db"
    committed, _ = _run_and_kill(pg_url, spool, 0.0, lambda c, s: c >= 3000)
    pg_server.stop()
    try:
        _, spooled = _run_and_kill(pg_url, spool, 1e6, lambda c, s: s >= 2000)
    finally:
        pg_server.start()
    with PostgresStore(pg_url, ("wind_speed",), station="k", spool=spool) as store:
        store.drain(60.0)
        assert store.count("samples") >= committed + spooled


def test_bad_urls_and_password_files_are_one_line_errors(pg_url, tmp_path, monkeypatch):
    bad = {
        "postgresql://user:secret@db.example/fleet": "does not belong on the command line",
        "postgresql://db.example/fleet": "give postgresql://USER@HOST:PORT/DB",
        "postgresql://u@db.example:notaport/fleet": "not a PostgreSQL URL",
        "postgresql://u@db.example": "give postgresql://USER@HOST:PORT/DB",
        "mysql://u@db.example/fleet": "give a SQLite file or postgresql://",
    }
    for url, message in bad.items():
        with pytest.raises(StoreError, match=message) as info:
            open_store(url)
        assert "\n" not in str(info.value) and "secret" not in str(info.value)
    assert connect_options("postgresql://u@db.example/f")["dsn"].endswith("sslmode=verify-full")
    assert "sslmode" not in connect_options("postgresql://u@127.0.0.1:5/f")["dsn"]
    monkeypatch.setenv("PGPASSFILE", str(tmp_path / "missing"))
    with pytest.raises(StoreError, match=r"PGPASSFILE .*missing: no such file"):
        open_store(pg_url)
    with pytest.raises(StoreError, match=r"--db-password-file .*nope"):
        open_store(pg_url, password_file=tmp_path / "nope")
    wrong = tmp_path / "wrong"
    wrong.write_text("not-the-password\n")
    with pytest.raises(StoreError, match="password authentication failed") as info:
        open_store(pg_url, password_file=wrong, spool=tmp_path / "sp.db")
    assert "\n" not in str(info.value)
    with pytest.raises(StoreError, match="station"):
        open_store(pg_url, station="bad name;")


def test_an_unreachable_database_at_start_spools_until_it_is_there(
    pg_server, tmp_path, monkeypatch
):
    monkeypatch.setenv("PGPASSFILE", str(pg_server.passfile(tmp_path)))
    url = pg_server.create_database("late")
    pg_server.stop()
    try:
        with pytest.raises(StoreError, match="cannot connect"):
            PostgresStore(url, COLS)  # no spool: nowhere to keep the rows
        store = PostgresStore(url, COLS, spool=tmp_path / "late.db", retry_interval=0.1)
        store.add_samples(samples(20))
        store.flush()
        assert store.spooled == 20
    finally:
        pg_server.start()
    store.drain(60.0)
    assert store.count("samples") == 20
    store.close()


def test_prune_drops_old_partitions_on_postgres_and_rows_on_sqlite(pg_url, pg_server, tmp_path):
    now = time.time()
    rows = samples(3, start=now - 100 * DAY) + samples(3, start=now - 10 * DAY)
    verdicts = [VerdictRow(7, now - 100 * DAY, "SAFE"), VerdictRow(7, now - 10 * DAY, "SAFE")]
    for store in (
        PostgresStore(pg_url, COLS, station="p"),
        SQLiteStore(tmp_path / "p.db", COLS, station="p"),
    ):
        with store:
            store.add_samples(rows)
            store.add_verdicts(verdicts)
            store.add_event(EventRow(now - 100 * DAY, None, "start", {}))
            store.flush()
            gone = store.prune(now - 90 * DAY)
            assert gone == {"samples": 3, "verdicts": 1, "events": 1}
            assert store.count("samples") == 3 and store.count("verdicts") == 1
    left = pg_server.psql(
        "SELECT count(*) FROM pg_inherits WHERE inhparent = 'samples'::regclass",
        pg_url.rsplit("/", 1)[1],
    )
    assert left.strip() == "1"


def test_the_writers_process_hands_its_blocks_to_postgresql_as_rows(pg_url, tmp_path):
    # the writer's messages carry blocks (SQLite inserts them as they are); PostgreSQL's
    # store takes rows, which the child rebuilds: every value, criterion and reason arrives
    from cranesense.store.process import StoreProcess

    given = [*samples(4, start=500.0), SampleRow(7, 9, 500.2, 500.3, {"theta": 0.25})]
    verdict = VerdictRow(
        7, 501.0, "DANGER", ("lift_off", "gust"), 2, {"wheel_load_FL": 0.0}, ("RR lifted",)
    )
    with StoreProcess(
        pg_url, COLS, ("wheel_load_FL",), station="dam-w", spool=tmp_path / "s.db"
    ) as store:
        store.add_samples(given)
        store.add_verdicts([verdict])
        store.flush()
        assert store.committed["samples"] == 5 and store.committed["verdicts"] == 1
        rows = store.samples(7, 499.0, 501.0, station="dam-w")
        v = store.verdicts(7, station="dam-w")
    assert [(r["sequence"], r["wind_speed"], r["theta"]) for r in rows] == [
        (0, 0.0, None),
        (1, 0.5, None),
        (2, 1.0, None),
        (3, 1.5, None),
        (9, None, 0.25),
    ]
    assert [(x["criteria"], x["reasons"], x["wheel_load_FL"]) for x in v] == [
        ("lift_off,gust", '["RR lifted"]', 0.0)
    ]
