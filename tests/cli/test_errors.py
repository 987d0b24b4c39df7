"""User mistakes: exit code 2, one ``error:`` line on stderr naming the key, no traceback."""

import json
import re
import subprocess
from importlib import resources

import pyarrow as pa
import pytest
from pyarrow import parquet as pq

from cranesense.cli.main import app
from cranesense.store import read_run, write_run

from .conftest import builtin_text


def _crane_preset_text() -> str:
    return (resources.files("cranesense.spec.presets") / "hydropower-150t.toml").read_text()


def _edit(text: str, pattern: str, replacement: str) -> str:
    new, n = re.subn(pattern, replacement, text, count=1, flags=re.MULTILINE)
    assert n == 1, f"pattern {pattern!r} not found"
    return new


def _no_payload_mass(text: str) -> str:
    head, payload = text.split("[payload]", 1)
    return head + "[payload]" + _edit(payload, r"^mass\s*=.*\n", "")


SCENARIO_CASES = {
    "missing payload mass": (_no_payload_mass, ["payload.mass", "missing"]),
    "duration not a number": (
        lambda t: _edit(t, r"^duration\s*=.*$", 'duration = "ten"'),
        ["duration", "'ten'"],
    ),
    "negative mass": (
        lambda t: _edit(t, r"^mass\s*=.*$", "mass = -5.0"),
        ["payload.mass", "-5.0"],
    ),
    "unknown turbulence": (
        lambda t: _edit(t, r"^turbulence\s*=.*$", 'turbulence = "gusty"'),
        ["wind.turbulence", "'gusty'"],
    ),
}


def _check_one_line(result, *needles: str) -> str:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("error: ")
    for needle in needles:
        assert needle in line
    assert "Traceback" not in result.output
    assert not isinstance(result.exception, Exception)  # SystemExit only
    return line


@pytest.mark.parametrize("case", list(SCENARIO_CASES))
def test_bad_scenario_file(runner, tmp_path, case):
    change, needles = SCENARIO_CASES[case]
    path = tmp_path / "bad.toml"
    path.write_text(change(builtin_text("calm")))
    result = runner.invoke(app, ["simulate", str(path), "--out", str(tmp_path / "x.parquet")])
    _check_one_line(result, str(path), *needles)
    assert not (tmp_path / "x.parquet").exists()


def test_crane_with_a_wrong_unit(runner, tmp_path):
    crane = tmp_path / "crane.toml"
    crane.write_text(
        _edit(
            _crane_preset_text(),
            r'^mass = \{ value = [0-9.]+, unit = "kg"',
            'mass = { value = 1.0, unit = "t"',
        )
    )
    result = runner.invoke(
        app, ["simulate", "calm", "--crane", str(crane), "--out", str(tmp_path / "x.parquet")]
    )
    _check_one_line(result, str(crane), "trolley.mass", "'t'", "'kg'")


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["simulate", "{tmp}/nothere.toml"], ["nothere.toml", "no such file"]),
        (["simulate", "no-such-scenario"], ["'no-such-scenario'", "calm"]),
        (["simulate", "calm", "--crane", "no-such-crane"], ["'no-such-crane'", "hydropower-150t"]),
        (["assess", "{tmp}/nothere.parquet"], ["nothere.parquet", "no such file"]),
        (["assess", "{tmp}"], ["is a directory"]),
    ],
)
def test_missing_things(runner, tmp_path, args, needles):
    args = [a.format(tmp=tmp_path) for a in args]
    _check_one_line(runner.invoke(app, args), *needles)


def test_assess_a_parquet_that_is_not_a_run(runner, tmp_path):
    path = tmp_path / "other.parquet"
    pq.write_table(pa.table({"time": [0.0, 1.0]}), path)
    _check_one_line(runner.invoke(app, ["assess", str(path)]), str(path), "not a cranesense run")
    text = tmp_path / "notes.parquet"
    text.write_text("hello")
    _check_one_line(runner.invoke(app, ["assess", str(text)]), str(text), "Parquet")


@pytest.mark.parametrize(
    ("change", "needles"),
    [
        (lambda m: m.pop("cranesense.crane"), ["cranesense.crane"]),
        (lambda m: m.update({"cranesense.crane": "{not json"}), ["cranesense.crane", "JSON"]),
        (
            lambda m: m.update(
                {"cranesense.nominal_wheel_load": json.dumps({"FL": 1.0, "FR": 2.0})}
            ),
            ["cranesense.nominal_wheel_load", "RL"],
        ),
        (
            lambda m: m.update(
                {
                    "cranesense.crane": json.dumps(
                        {**json.loads(m["cranesense.crane"]), "safety": {"wheel_load_alarm": 2}}
                    )
                }
            ),
            ["cranesense.crane", "safety"],
        ),
    ],
)
def test_assess_a_run_with_broken_metadata(runner, tmp_path, short_run, change, needles):
    channels, metadata = read_run(short_run)
    change(metadata)
    path = write_run(tmp_path / "broken.parquet", channels, metadata)
    _check_one_line(runner.invoke(app, ["assess", str(path)]), str(path), *needles)


def test_run_without_a_needed_column(runner, tmp_path, short_run):
    channels, metadata = read_run(short_run)
    del channels["vertical_lift"]
    path = write_run(tmp_path / "partial.parquet", channels, metadata)
    _check_one_line(runner.invoke(app, ["assess", str(path)]), str(path), "vertical_lift")


def test_real_process_prints_one_line_and_no_traceback(cranesense_exe, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(_edit(builtin_text("calm"), r"^turbulence\s*=.*$", 'turbulence = "gusty"'))
    proc = subprocess.run(
        [cranesense_exe, "simulate", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ") and "wind.turbulence" in lines[0] and "gusty" in lines[0]
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize(
    "args, needles",
    [
        (["emulate", "calm", "--rate", "nan"], ["--rate nan"]),
        (["emulate", "calm", "--rate", "inf"], ["--rate inf"]),
        (["emulate", "plant", "--model-rate", "0"], ["--model-rate 0"]),
        (["emulate", "calm", "--speed", "nan"], ["--speed", "'nan'"]),
        (
            ["emulate", "plant", "--plant-fault", "sensor=nosuch:bias:1"],
            ["--plant-fault: sensor fault on 'nosuch'", "rail_gap_RL"],
        ),
        (["emulate", "calm", "--to", "127.0.0.1:0"], ["--to", "port 0 is no destination"]),
        (["emulate", "calm", "--crane-id", "4294967295", "--cranes", "2"], ["4294967295"]),
        (["serve", "--model", "gaps", "--rate", "nan"], ["--rate nan"]),
        (["serve", "--model", "gaps", "--stale-periods", "inf"], ["--stale-periods inf"]),
        (["train", "DATASET", "--out", "m", "--lr", "-1"], ["--lr -1"]),
        (["train", "DATASET", "--out", "m", "--lr", "nan"], ["--lr nan"]),
        (["train", "DATASET", "--out", "m", "--max-time", "0"], ["--max-time 0"]),
    ],
)
def test_numbers_that_are_not_finite_or_positive_are_refused(runner, tmp_path, args, needles):
    args = [str(tmp_path / a) if a in ("DATASET", "m") else a for a in args]
    _check_one_line(runner.invoke(app, args), *needles)


def test_a_binary_file_where_a_toml_file_goes_is_named(runner, tmp_path):
    garbage = tmp_path / "garbage.toml"
    garbage.write_bytes(bytes(range(128, 256)) * 3)
    _check_one_line(runner.invoke(app, ["simulate", str(garbage)]), "garbage.toml", "UTF-8")
    line = _check_one_line(
        runner.invoke(app, ["simulate", "calm", "--crane", str(garbage)]), "garbage.toml"
    )
    assert "not a text file" in line


def test_an_output_path_that_is_a_folder_or_under_a_file_is_named(runner, tmp_path):
    folder = tmp_path / "figures"
    folder.mkdir()
    plain = tmp_path / "plain"
    plain.write_text("")
    base = ["stability", "--load", "20t"]
    _check_one_line(runner.invoke(app, [*base, "--out", str(folder)]), "figures", "directory")
    _check_one_line(
        runner.invoke(app, [*base, "--out", str(plain / "x.png")]), "plain", "not a folder"
    )
    assert plain.read_text() == "" and list(folder.iterdir()) == []


def test_serve_names_a_bad_data_dir_ca_file_or_model_path(runner, tmp_path):
    plain = tmp_path / "plain"
    plain.write_text("")
    not_pem = tmp_path / "ca.pem"
    not_pem.write_text("not a certificate\n")
    base = ["serve", "--model", "gaps", "--db", str(tmp_path / "s.db"), "--http", "127.0.0.1:0"]
    tls = [*base, "--mqtt", "mqtts://127.0.0.1:8883"]
    cases = [
        ([*tls, "--mqtt-ca", str(tmp_path / "nosuch.pem")], ["--mqtt-ca", "No such file"]),
        ([*tls, "--mqtt-ca", str(not_pem)], ["--mqtt-ca", "no PEM CA certificate"]),
        ([*tls, "--mqtt-ca", str(tmp_path)], ["--mqtt-ca", "directory"]),
        (
            [*base, "--mqtt", "mqtt://127.0.0.1:1883", "--mqtt-ca", str(not_pem)],
            ["--mqtt-ca", "only for an mqtts:// broker"],
        ),
        ([*tls, "--data-dir", str(plain)], ["--data-dir", "not a folder"]),
        ([*tls, "--data-dir", str(plain / "sub")], ["--data-dir", "Not a directory"]),
        (["serve", "--model", str(plain)], ["plain", "a file, not a model folder"]),
        (["train", str(plain), "--out", str(tmp_path / "m")], ["a file, not a dataset folder"]),
        (["doe-report", str(plain)], ["a file, not a dataset folder"]),
    ]
    for args, needles in cases:
        _check_one_line(runner.invoke(app, args), *needles)
    assert plain.read_text() == "" and not (tmp_path / "s.db").exists()
