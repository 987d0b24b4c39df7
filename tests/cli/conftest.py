"""Shared fixtures of the CLI tests: one short simulated run, made once through the CLI."""

import re
import sys
from importlib import resources
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cranesense.cli.main import app

SHORT_DURATION = 2.0


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    return (resources.files("cranesense.spec.scenarios") / f"{name}.toml").read_text()


@pytest.fixture(scope="session")
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture(scope="session")
def cranesense_exe() -> str:
    """The installed console script of this environment."""
    exe = Path(sys.executable).parent / "cranesense"
    assert exe.exists(), f"console script not installed at {exe}"
    return str(exe)


@pytest.fixture(scope="session")
def short_scenario(tmp_path_factory) -> Path:
    """``calm`` cut to 2 s, as a scenario TOML file."""
    text = builtin_text("calm")
    text, n = re.subn(r"(?m)^duration\s*=.*$", f"duration = {SHORT_DURATION}", text, count=1)
    assert n == 1
    text, n = re.subn(r"(?m)^name\s*=.*$", 'name = "calm-short"', text, count=1)
    assert n == 1
    path = tmp_path_factory.mktemp("scenario") / "calm-short.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="session")
def short_run(tmp_path_factory, runner, short_scenario) -> Path:
    """The short scenario simulated through ``cranesense simulate``."""
    out = tmp_path_factory.mktemp("run") / "short.parquet"
    result = runner.invoke(app, ["simulate", str(short_scenario), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out
