"""``cranesense simulate`` and the run file it writes."""

import json

import numpy as np
import pytest
import tomli_w

from cranesense.cli import runfile
from cranesense.cli import simulate as simulate_cmd
from cranesense.cli.main import app
from cranesense.physics import simulation
from cranesense.physics.model import CHANNELS
from cranesense.physics.simulation import payload_mass
from cranesense.spec import WHEELS, CraneSpec, load_crane, load_scenario
from cranesense.store import read_run

from .conftest import SHORT_DURATION

CONTRACT = (
    "time", "trolley_x", "trolley_speed", "gantry_y", "theta", "phi", "rope_length",
    "rope_tension", "wheel_load_FL", "wheel_load_FR", "wheel_load_RL", "wheel_load_RR",
    "lateral_offset", "vertical_lift", "wind_speed", "trolley_torque",
    "payload_mass", "wind_direction",
)  # fmt: skip


def test_run_file_has_the_contract_columns_and_metadata(short_run, short_scenario):
    channels, metadata = read_run(short_run)
    assert set(CONTRACT) <= set(channels)
    assert list(channels) == [*CHANNELS, "payload_mass", "wind_direction"]
    n = int(SHORT_DURATION * 100) + 1
    assert all(len(v) == n for v in channels.values())
    np.testing.assert_allclose(channels["time"][[0, -1]], [0.0, SHORT_DURATION])

    scenario = load_scenario(short_scenario)
    crane = load_crane()
    np.testing.assert_array_equal(channels["payload_mass"], payload_mass(crane, scenario))
    assert channels["payload_mass"][0] == 21_500.0  # 20 t gate + 1.5 t lifting beam
    np.testing.assert_array_equal(channels["wind_direction"], scenario.wind.direction)

    assert set(runfile.METADATA_KEYS) <= set(metadata)
    assert metadata["cranesense.model"] == "reduced"
    assert metadata["cranesense.solver"] == "RK4"
    assert metadata["cranesense.version"] == __import__("cranesense").__version__
    crane_json = json.loads(metadata["cranesense.crane"])
    assert crane_json["provenance"]["trolley.mass"].startswith("assumed")
    rebuilt = CraneSpec.model_validate(crane_json)
    assert rebuilt == crane
    assert metadata["cranesense.spec_hash"] == crane.spec_hash()
    assert json.loads(metadata["cranesense.scenario"])["name"] == "calm-short"
    nominal = json.loads(metadata["cranesense.nominal_wheel_load"])
    assert nominal == pytest.approx(simulation.nominal_wheel_loads(crane, scenario))
    assert sorted(nominal) == sorted(WHEELS)


def test_run_file_reads_back_into_the_same_result(short_run, short_scenario):
    direct = simulation.simulate(load_scenario(short_scenario))
    back = runfile.load_result(short_run)
    assert back.scenario == direct.scenario
    assert back.crane == direct.crane
    assert back.nominal_wheel_load == direct.nominal_wheel_load
    for name, values in direct.channels.items():
        np.testing.assert_array_equal(back.channels[name], values)


def test_default_output_is_scenario_name_in_cwd(runner, tmp_path, monkeypatch, short_scenario):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["simulate", str(short_scenario)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "calm-short.parquet").is_file()
    line = result.stdout.strip()
    assert "\n" not in line
    assert "calm-short.parquet" in line and "201 samples" in line and "real time" in line


def test_crane_option_is_used(runner, tmp_path, short_scenario):
    preset = load_crane()
    heavy = preset.with_values(trolley={"mass": 15_000.0})
    crane_file = tmp_path / "heavy.toml"
    crane_file.write_text(_crane_toml(heavy, name="heavy"))
    out = tmp_path / "heavy.parquet"
    result = runner.invoke(
        app, ["simulate", str(short_scenario), "--crane", str(crane_file), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    rf = runfile.load_run(out)
    assert rf.crane.name == "heavy"
    assert rf.crane.trolley.mass == 15_000.0
    assert rf.crane.provenance["trolley.mass"] == "user file"
    scenario = load_scenario(short_scenario)
    expected = simulation.nominal_wheel_loads(rf.crane, scenario)
    assert rf.nominal_wheel_load == pytest.approx(expected)
    lighter = simulation.nominal_wheel_loads(preset, scenario)
    assert all(rf.nominal_wheel_load[w] > lighter[w] + 9_000 for w in WHEELS)  # +3.88 t / 4


def _crane_toml(crane: CraneSpec, name: str) -> str:
    def present(d: dict) -> dict:  # TOML has no null: a missing key is the default
        return {k: present(v) if isinstance(v, dict) else v for k, v in d.items() if v is not None}

    groups = {g: v for g, v in crane.values().items() if isinstance(v, dict)}
    return tomli_w.dumps({"name": name, **present(groups)})


@pytest.mark.parametrize("duration", [30.0, 60.0])
def test_progress_is_passed_for_long_runs_when_simulate_takes_it(
    runner, tmp_path, monkeypatch, short_scenario, duration
):
    real = simulation.simulate
    calls = []

    def with_progress(scenario, crane=None, solver=None, progress=None):
        calls.append(progress)
        if progress is not None:
            for f in (0.0, 0.5, 1.0):
                progress(f)
        return real(scenario.model_copy(update={"duration": 1.0}), crane, solver)

    monkeypatch.setattr(simulation, "simulate", with_progress)
    sc = tmp_path / "long.toml"
    sc.write_text(short_scenario.read_text().replace("duration = 2.0", f"duration = {duration}"))
    result = runner.invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "long.parquet")])
    assert result.exit_code == 0, result.output
    assert len(calls) == 1
    assert callable(calls[0]) == (duration >= simulate_cmd.PROGRESS_MIN_DURATION)


def test_no_progress_keyword_when_simulate_lacks_it(runner, tmp_path, monkeypatch, short_scenario):
    real = simulation.simulate
    seen = []

    def without_progress(scenario, crane=None, solver=None):
        seen.append(scenario.duration)
        return real(scenario.model_copy(update={"duration": 1.0}), crane, solver)

    monkeypatch.setattr(simulation, "simulate", without_progress)
    sc = tmp_path / "long.toml"
    sc.write_text(short_scenario.read_text().replace("duration = 2.0", "duration = 120.0"))
    result = runner.invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "long.parquet")])
    assert result.exit_code == 0, result.output
    assert seen == [120.0]
    assert not simulate_cmd.accepts_progress(without_progress)


def test_real_simulate_drives_the_progress_bar(runner, tmp_path, monkeypatch, short_scenario):
    real = simulation.simulate
    if not simulate_cmd.accepts_progress(real):
        pytest.skip("simulate has no progress keyword yet")
    fractions = []

    def spy(scenario, crane=None, solver=None, progress=None):
        assert progress is not None

        def both(f):
            fractions.append(f)
            progress(f)

        return real(scenario, crane, solver, progress=both)

    monkeypatch.setattr(simulation, "simulate", spy)
    sc = tmp_path / "minute.toml"
    sc.write_text(short_scenario.read_text().replace("duration = 2.0", "duration = 60.0"))
    out = tmp_path / "minute.parquet"
    result = runner.invoke(app, ["simulate", str(sc), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert fractions and fractions[-1] == pytest.approx(1.0)
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert "6001 samples" in result.stdout
