"""``cranesense report``: every figure present, Table 5 equal to ``cranesense assess``."""

from __future__ import annotations

import base64
import json
import re

import pytest

from cranesense.cli.main import app
from cranesense.report.html import FIGURES
from cranesense.spec import WHEELS
from cranesense.store.database import SampleRow, SQLiteStore, VerdictRow
from cranesense.stream import protocol as proto
from cranesense.stream.service import VERDICT_COLUMNS


def figures_in(text: str) -> dict[str, bytes]:
    found = re.findall(
        r'<figure id="([^"]+)"><img alt="[^"]*" src="data:image/png;base64,([^"]+)"', text
    )
    return {key: base64.b64decode(data) for key, data in found}


def table5(text: str) -> dict[str, float]:
    return {
        k: float(v) for k, v in re.findall(r'<tr data-key="([^"]+)" data-value="([^"]+)"', text)
    }


def test_report_of_a_run_matches_assess(runner, short_run, tmp_path):
    out = tmp_path / "r.html"
    pngs = tmp_path / "png"
    result = runner.invoke(app, ["report", str(short_run), "--out", str(out), "--png", str(pngs)])
    assert result.exit_code == 0, result.output
    text = out.read_text()
    figs = figures_in(text)
    assert set(figs) == {key for key, _ in FIGURES}
    assert all(data.startswith(b"\x89PNG") and len(data) > 10_000 for data in figs.values())
    assert sorted(p.name for p in pngs.iterdir()) == sorted(f"{k}.png" for k, _ in FIGURES)
    assessed = json.loads(runner.invoke(app, ["assess", str(short_run), "--json"]).stdout)
    state = assessed["state"]
    values = table5(text)
    for w in WHEELS:
        assert values[f"wheel_load_{w}"] == pytest.approx(state["wheel_loads"][w], rel=1e-12)
    assert values["lateral_offset"] == pytest.approx(state["lateral_offset"] * 1e3, abs=1e-12)
    assert values["vertical_lift"] == pytest.approx(state["vertical_lift"] * 1e3, abs=1e-12)
    assert re.search(rf'id="verdict">{assessed["verdict"]}<', text)
    assert "hydropower-150t" in text and "trolley.mass" in text  # the spec, with provenance


def test_report_from_a_service_database(runner, tmp_path):
    db = tmp_path / "svc.db"
    with SQLiteStore(db, [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS)) as store:
        for k in range(200):
            t = 1000.0 + 0.01 * k
            store.add_samples([SampleRow(4, k, t, t, {"wind_speed": 20.0 + k * 0.01})])
            load = 80e3 - 200.0 * k  # unloading to 40 kN: an alarm
            values = {f"wheel_load_{w}": load for w in WHEELS} | {
                "lateral_offset": 0.001,
                "vertical_lift": 0.0,
                **{f"nominal_wheel_load_{w}": 80e3 for w in WHEELS},
            }
            store.add_verdicts([VerdictRow(4, t + 0.001, "SAFE", (), 1, values)])
    out = tmp_path / "db.html"
    result = runner.invoke(app, ["report", "--db", str(db), "--crane", "4", "--out", str(out)])
    assert result.exit_code == 0, result.output
    text = out.read_text()
    assert 'id="verdict">DANGER<' in text
    assert table5(text)["wheel_load_FL"] == pytest.approx(80e3 - 200.0 * 199)
    # no carriage speeds or positions were stored: the paper's five figures only
    assert set(figures_in(text)) == {key for key, _ in FIGURES} - {"figure-carriages"}


def test_report_needs_one_source(runner, tmp_path):
    result = runner.invoke(app, ["report", "--out", str(tmp_path / "x.html")])
    assert result.exit_code == 2
    assert "either RUN.parquet or --db" in result.stderr
    missing = runner.invoke(app, ["report", "--db", str(tmp_path / "none.db"), "--crane", "1"])
    assert missing.exit_code == 2


def test_report_refuses_db_options_with_a_run_and_a_file_that_is_no_store(
    runner, short_run, tmp_path
):
    out = tmp_path / "x.html"
    for extra in (["--crane", "4"], ["--from", "10", "--to", "20"], ["--spec", "hydropower-150t"]):
        result = runner.invoke(app, ["report", str(short_run), *extra, "--out", str(out)])
        assert result.exit_code == 2, result.output
        assert extra[0] in result.stderr and "for --db only" in result.stderr
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"not sqlite at all, " * 100)
    for db, needle in ((empty, "not a cranesense database"), (junk, "not a SQLite database")):
        result = runner.invoke(app, ["report", "--db", str(db), "--crane", "1", "--out", str(out)])
        assert result.exit_code == 2, result.output
        assert needle in result.stderr and result.stderr.count("\n") == 1
    assert empty.read_bytes() == b""  # opening it did not write a schema into it
    backwards = runner.invoke(
        app, ["report", "--db", str(empty), "--crane", "1", "--from", "5", "--to", "1"]
    )
    assert backwards.exit_code == 2 and "--from must be before --to" in backwards.stderr
    assert not out.exists()
