"""``cranesense demo``: runs, verdict tables and figures for the demo scenarios."""

from cranesense.cli import demo as demo_cmd
from cranesense.cli import runfile
from cranesense.cli.main import app
from cranesense.spec import scenario_names

PNG = b"\x89PNG\r\n\x1a\n"


def test_demo_writes_a_run_and_a_figure_per_scenario(runner, tmp_path):
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--out", str(out), "--no-service"])
    assert result.exit_code == 0, result.output
    present = [n for n in demo_cmd.DEMO_SCENARIOS if n in scenario_names()]
    assert {"paper-hazard", "calm"} <= set(present)
    expected = sorted([f"{n}.parquet" for n in present] + [f"{n}.png" for n in present])
    assert sorted(p.name for p in out.iterdir()) == expected
    for name in present:
        assert (out / f"{name}.png").read_bytes()[:8] == PNG
        rf = runfile.load_run(out / f"{name}.parquet")
        assert rf.scenario_name == name
        assert f"{name} on hydropower-150t" in result.stdout
    assert result.stdout.count("verdict: ") == len(present)
    assert str(out) in result.stdout


def test_demo_skips_a_missing_scenario_with_a_note(runner, tmp_path, monkeypatch):
    monkeypatch.setattr(demo_cmd, "DEMO_SCENARIOS", ("calm", "no-such-demo"))
    result = runner.invoke(app, ["demo", "--out", str(tmp_path), "--no-service"])
    assert result.exit_code == 0, result.output
    assert "note: built-in scenario 'no-such-demo' is not available; skipped" in result.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calm.parquet", "calm.png"]


def test_demo_default_folder(runner, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(demo_cmd, "DEMO_SCENARIOS", ("calm",))
    result = runner.invoke(app, ["demo", "--no-service"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "cranesense-demo" / "calm.png").is_file()


def test_demo_into_a_file_is_one_line_error(runner, tmp_path):
    target = tmp_path / "taken"
    target.write_text("not a folder")
    result = runner.invoke(app, ["demo", "--out", str(target), "--no-service"])
    assert result.exit_code == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert str(target) in result.stderr


def test_demo_plays_paper_hazard_through_the_service(runner, tmp_path, monkeypatch):
    from cranesense.cli import demo_service

    monkeypatch.setattr(demo_cmd, "DEMO_SCENARIOS", ("calm",))
    monkeypatch.setattr(demo_service, "TRAIN_SECONDS", 3.0)
    monkeypatch.setattr(demo_service, "PLAY_SPEED", 10.0)
    out = tmp_path / "demo"
    result = runner.invoke(app, ["demo", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "through the real service" in result.stdout
    lines = [ln for ln in result.stdout.splitlines() if "crane 1" in ln and "wheel loads" in ln]
    assert len(lines) >= 3  # verdicts printed as they arrived, on every change
    assert "STOP recommended" in result.stdout  # 27 m/s is beyond the wind alarm
    assert (out / "service" / "model" / "model.json").is_file()
    assert (out / "service" / "service.db").is_file()
    again = runner.invoke(app, ["demo", "--out", str(out)])
    assert "using the fast surrogate" in again.stdout  # trained once, reused
