"""Reading scenario files (TOML) and the built-in scenarios."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from cranesense.scenario.model import Scenario
from cranesense.spec.loading import SpecError, format_validation_error, read_toml

_BUILTIN = "cranesense.scenario.builtin"


def scenario_names() -> list[str]:
    """Names of the built-in scenarios."""
    files = resources.files(_BUILTIN).iterdir()
    return sorted(f.name[: -len(".toml")] for f in files if f.name.endswith(".toml"))


def parse_scenario(data: dict[str, Any], source: str = "scenario") -> Scenario:
    """Validate a scenario mapping (as read from TOML)."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise SpecError(format_validation_error(source, exc, data)) from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a scenario TOML file."""
    text = str(name_or_path)
    if text in scenario_names():
        with resources.as_file(resources.files(_BUILTIN) / f"{text}.toml") as p:
            return parse_scenario(read_toml(p), source=f"scenario {text}")
    path = Path(text)
    if not path.exists() and path.suffix != ".toml":
        raise SpecError(
            f"scenario {text!r}: neither a built-in ({', '.join(scenario_names())}) nor a file"
        )
    return parse_scenario(read_toml(path), source=str(path))
