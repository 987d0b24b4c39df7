"""``cranesense scenarios``, bare ``cranesense`` and usage mistakes."""

import subprocess

import pytest

from cranesense.cli.main import app
from cranesense.spec import load_scenario, scenario_names


def test_scenarios_lists_every_builtin_with_its_description(runner):
    result = runner.invoke(app, ["scenarios"])
    assert result.exit_code == 0, result.output
    flat = " ".join(result.stdout.split())
    for name in scenario_names():
        assert name in result.stdout
        first_words = " ".join(load_scenario(name).description.split()[:4])
        assert first_words in flat


def test_installed_console_script_lists_scenarios(cranesense_exe):
    proc = subprocess.run(
        [cranesense_exe, "scenarios"], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert "paper-hazard" in proc.stdout and "calm" in proc.stdout
    assert proc.stderr == ""


def test_bare_command_shows_help(runner):
    result = runner.invoke(app, [])
    assert result.exit_code == 0
    for verb in ("scenarios", "simulate", "assess", "demo"):
        assert verb in result.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["assess"], "Missing argument 'RUN.parquet'"),
        (["frobnicate"], "No such command 'frobnicate'"),
        (["simulate", "calm", "--bogus"], "--bogus"),
    ],
)
def test_usage_mistakes_are_one_line(runner, args, needle):
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0]
    assert result.stdout == ""


@pytest.mark.parametrize(
    ("args", "units"),
    [
        (["advise", "--help"], ["Mean wind speed [m/s]", "Wind direction [deg from +x]"]),
        (["emulate", "--help"], ["time the faults appear [s]"]),
        (["serve", "--help"], ["Sensor rate per crane [Hz]"]),
    ],
)
def test_help_keeps_the_units_in_brackets(runner, args, units):
    # Rich markup would read "[m/s]" or "[s]" as a style tag and print nothing for it
    result = runner.invoke(app, args, env={"COLUMNS": "300"})
    assert result.exit_code == 0, result.output
    flat = " ".join(result.stdout.replace("│", " ").split())
    for text in units:
        assert text in flat
