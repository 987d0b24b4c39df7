"""The fleet database's readers and commands: ``store copy`` twice is once, ``report`` and the
live page's replay give the same figures from PostgreSQL as from the station's SQLite file."""

from __future__ import annotations

import asyncio
import math
import re

import pytest
from aiohttp import web
from aiohttp.test_utils import TestClient, TestServer
from typer.testing import CliRunner

from cranesense.cli.main import app
from cranesense.cli.report import stored_channels
from cranesense.spec import WHEELS
from cranesense.store.database import EventRow, SampleRow, SQLiteStore, VerdictRow
from cranesense.store.postgres import PostgresStore
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS
from cranesense.web import live


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture
def station_file(tmp_path):
    """A station's SQLite file with one crane unloading to an alarm (as a service stores it)."""
    db = tmp_path / "station.db"
    with SQLiteStore(
        db, [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS), station="dam-a"
    ) as store:
        for k in range(200):
            t = 1000.0 + 0.01 * k
            store.add_samples([SampleRow(4, k, t, t, {"wind_speed": 20.0 + k * 0.01})])
            load = 80e3 - 200.0 * k
            values = {f"wheel_load_{w}": load for w in WHEELS} | {
                "lateral_offset": 0.001,
                "vertical_lift": 0.0,
                **{f"nominal_wheel_load_{w}": 80e3 for w in WHEELS},
            }
            verdict = "DANGER" if load < 50e3 else "SAFE"
            store.add_verdicts([VerdictRow(4, t + 0.001, verdict, (), 1, values, ("r",))])
        store.add_event(EventRow(999.0, None, "start", {"model": 1}))
    return db


def table5(text: str) -> dict[str, str]:
    return dict(re.findall(r'<tr data-key="([^"]+)" data-value="([^"]+)"', text))


def test_store_copy_twice_is_once_and_report_matches_sqlite(runner, station_file, pg_url, tmp_path):
    for _ in range(2):
        result = runner.invoke(app, ["store", "copy", str(station_file), pg_url])
        assert result.exit_code == 0, result.output
        assert "station dam-a: 200 samples, 200 verdicts, 1 events" in result.output
    with PostgresStore(pg_url, readonly=True) as fleet:
        assert fleet.count("samples", station="dam-a") == 200
        assert fleet.count("verdicts") == 200 and fleet.count("events") == 1
        assert [(c["station"], c["source"], c["verdict"]) for c in fleet.fleet()] == [
            ("dam-a", 4, "DANGER")
        ]
    reports = {}
    for name, db in (("sqlite", str(station_file)), ("pg", pg_url)):
        out = tmp_path / f"{name}.html"
        args = ["report", "--db", db, "--station", "dam-a", "--crane", "4", "--out", str(out)]
        result = runner.invoke(app, [*args, "--from", "1000.5", "--to", "1001.8"])
        assert result.exit_code == 0, result.output
        reports[name] = out.read_text()
    assert table5(reports["pg"]) == table5(reports["sqlite"]) and table5(reports["pg"])
    assert 'id="verdict">DANGER<' in reports["pg"]
    lite, nominal_lite = stored_channels(station_file, 4, 1000.5, 1001.8, "dam-a")
    pg, nominal_pg = stored_channels(pg_url, 4, 1000.5, 1001.8, "dam-a")
    assert nominal_pg == nominal_lite
    assert set(pg) == set(lite)
    for key in lite:
        assert pg[key].tolist() == pytest.approx(lite[key].tolist(), nan_ok=True), key


def test_report_and_copy_errors_are_one_line(runner, station_file, pg_url, tmp_path):
    cases = [
        (["report", "--db", pg_url, "--crane", "4"], "needs --station"),
        (["report", "--db", pg_url, "--station", "dam-z", "--crane", "4"], "not a cranesense"),
        (["store", "copy", str(tmp_path / "none.db"), pg_url], "no such database"),
        (["store", "copy", str(station_file), "fleet.db"], "give the fleet database"),
        (["store", "prune", "--db", str(station_file), "--older-than", "soon"], "90d"),
        (["store", "prune", "--db", str(station_file), "--older-than", "0d"], "every row"),
        (["store", "prune", "--db", pg_url, "--older-than", "99999999999w"], "before 1970"),
        (["serve", "--model", "gaps", "--db", "postgresql://u:pw@h/db"], "PGPASSFILE"),
        (["serve", "--model", "gaps", "--db", "postgresql://h/db"], "USER@HOST"),
    ]
    for args, message in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert message in result.stderr, (args, result.stderr)
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    result = runner.invoke(app, ["store", "copy", str(station_file), pg_url])
    assert result.exit_code == 0
    result = runner.invoke(app, ["report", "--db", pg_url, "--station", "dam-z", "--crane", "4"])
    assert (
        result.exit_code == 2 and "no judged samples of crane 4 of station dam-z" in result.stderr
    )
    result = runner.invoke(app, ["store", "prune", "--db", pg_url, "--older-than", "90d"])
    assert result.exit_code == 0 and "200 samples" in result.output  # t = 1000 s: 1970


def test_replay_and_fleet_view_read_the_fleet_database(station_file, pg_url):
    copied = CliRunner().invoke(app, ["store", "copy", str(station_file), pg_url])
    assert copied.exit_code == 0
    pg = PostgresStore(pg_url, station="dam-a", readonly=True)
    lite = SQLiteStore(station_file)

    async def fetch(store, path):
        application = web.Application()
        live.mount(application, lambda: {"cranes": []}, store)
        async with TestClient(TestServer(application)) as client:
            response = await client.get(path)
            assert response.status == 200, await response.text()
            return await response.json()

    try:
        path = "/history?crane=4&from=1000.5&to=1001"
        from_pg, from_lite = asyncio.run(fetch(pg, path)), asyncio.run(fetch(lite, path))
        assert len(from_pg["samples"]) == 51 and len(from_pg["verdicts"]) > 50
        assert from_pg == from_lite
        other = asyncio.run(fetch(pg, path + "&station=dam-b"))
        assert other["samples"] == []
        fleet = asyncio.run(fetch(pg, "/fleet.json"))["cranes"]
        assert [(c["station"], c["source"], c["verdict"]) for c in fleet] == [
            ("dam-a", 4, "DANGER")
        ]
        assert math.isclose(fleet[0]["time"], 1001.991)
        page = asyncio.run(_text(pg, "/fleet"))
        assert "fleet.json" in page and "<script" in page and "http" not in page.split("<body>")[1]
    finally:
        pg.close()
        lite.close()


async def _text(store, path):
    application = web.Application()
    live.mount(application, lambda: {"cranes": []}, store)
    async with TestClient(TestServer(application)) as client:
        response = await client.get(path)
        return await response.text()
