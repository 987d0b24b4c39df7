"""Reading crane and scenario files (TOML), turning validation errors into one clear line."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, get_args

from pydantic import BaseModel, ValidationError

from cranesense.spec.crane import CraneSpec
from cranesense.spec.scenario import Scenario

_PRESETS = "cranesense.spec.presets"
_SCENARIOS = "cranesense.spec.scenarios"


class SpecError(ValueError):
    """A crane or scenario file that cannot be used; the message is one line for the user."""


def format_validation_error(source: str, error: ValidationError, data: dict[str, Any]) -> str:
    """One line naming the first offending key, its value and what is wrong."""
    first = error.errors()[0]
    loc = [str(p) for p in first["loc"]]
    key = ".".join(loc) if loc else "(top level)"
    message = first["msg"]
    if first["type"] == "missing":
        return f"{source}: missing key {key!r}"
    if first["type"] == "extra_forbidden":
        return f"{source}: unknown key {key!r}"
    value = _lookup(data, first["loc"])
    shown = f" = {value!r}" if value is not _MISSING else ""
    return f"{source}: {key}{shown}: {message}"


_MISSING = object()


def _lookup(data: Any, loc: tuple[Any, ...]) -> Any:
    for part in loc:
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, list | tuple) and isinstance(part, int) and part < len(data):
            data = data[part]
        else:
            return _MISSING
    return data


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file, raising :class:`SpecError` with the file and line on bad syntax."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SpecError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not a text file (TOML is UTF-8; byte {exc.start})") from None


def unwrap_values(
    model: type[BaseModel], data: dict[str, Any], source: str, default_provenance: str
) -> tuple[dict[str, Any], dict[str, str]]:
    """Split ``{value, unit, source}`` tables into plain values and a provenance map.

    A value may be written bare (``mass = 1.0``) or as a table
    (``mass = { value = 1.0, unit = "kg", source = "paper" }``); a stated unit must be the
    field's SI unit.
    """
    provenance: dict[str, str] = {}
    return _unwrap(model, data, source, default_provenance, "", provenance), provenance


def _unwrap(
    model: type[BaseModel],
    data: dict[str, Any],
    source: str,
    default: str,
    prefix: str,
    provenance: dict[str, str],
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, raw in data.items():
        field = model.model_fields.get(key)
        dotted = f"{prefix}{key}"
        sub = _submodel(field.annotation) if field is not None else None
        if sub is not None and isinstance(raw, dict):
            out[key] = _unwrap(sub, raw, source, default, f"{dotted}.", provenance)
            continue
        if isinstance(raw, dict) and "value" in raw and field is not None:
            extra = set(raw) - {"value", "unit", "source"}
            if extra:
                raise SpecError(f"{source}: {dotted}: unknown entries {sorted(extra)}")
            unit = (field.json_schema_extra or {}).get("unit") if field else None
            if "unit" in raw and unit is not None and raw["unit"] != unit:
                raise SpecError(
                    f"{source}: {dotted} unit = {raw['unit']!r}: expected {unit!r} (SI)"
                )
            provenance[dotted] = str(raw.get("source", default))
            out[key] = raw["value"]
        else:
            if field is not None and sub is None:
                provenance[dotted] = default
            out[key] = raw
    return out


def _submodel(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    # an optional group (``Buffer | None``)
    models = [a for a in get_args(annotation) if isinstance(a, type) and issubclass(a, BaseModel)]
    return models[0] if len(models) == 1 else None


def parse_crane(
    data: dict[str, Any], source: str = "crane", default_provenance: str = "user file"
) -> CraneSpec:
    """Validate a crane parameter mapping (as read from TOML) into a :class:`CraneSpec`."""
    values, provenance = unwrap_values(CraneSpec, data, source, default_provenance)
    values.pop("provenance", None)
    _older_provenance(data, provenance, default_provenance)
    try:
        spec = CraneSpec.model_validate(values)
    except ValidationError as exc:
        raise SpecError(format_validation_error(source, exc, values)) from None
    return spec.model_copy(update={"provenance": provenance})


_OLDER_KEYS = (
    ("aerodynamics", "trolley_elevation", "gantry", "rail_height"),
    ("aerodynamics", "height_factor", "aerodynamics", "height_profile"),
)
"""Keys of older crane files and the keys that took them over (see ``migrate_older_keys``)."""


def _older_provenance(data: dict[str, Any], provenance: dict[str, str], default: str) -> None:
    """Give a key read from an older one the older key's provenance."""
    for group, key, new_group, new_key in _OLDER_KEYS:
        raw = (data.get(group) or {}).get(key) if isinstance(data.get(group), dict) else None
        if raw is None or new_key in (data.get(new_group) or {}):
            continue
        where = raw.get("source", default) if isinstance(raw, dict) else default
        provenance[f"{new_group}.{new_key}"] = f"{where} (read from {group}.{key})"


def crane_presets() -> list[str]:
    """Names of the built-in crane presets."""
    files = resources.files(_PRESETS).iterdir()
    return sorted(f.name[: -len(".toml")] for f in files if f.name.endswith(".toml"))


def load_crane(name_or_path: str | Path | None = None) -> CraneSpec:
    """A built-in preset by name (default ``hydropower-150t``) or a crane TOML file."""
    if name_or_path is None:
        name_or_path = "hydropower-150t"
    text = str(name_or_path)
    if text in crane_presets():
        with resources.as_file(resources.files(_PRESETS) / f"{text}.toml") as p:
            return parse_crane(read_toml(p), source=f"preset {text}", default_provenance="preset")
    path = Path(text)
    if not path.exists() and path.suffix != ".toml":
        raise SpecError(
            f"crane {text!r}: neither a preset ({', '.join(crane_presets())}) nor a file"
        )
    return parse_crane(read_toml(path), source=str(path))


def scenario_names() -> list[str]:
    """Names of the built-in scenarios."""
    files = resources.files(_SCENARIOS).iterdir()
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
        with resources.as_file(resources.files(_SCENARIOS) / f"{text}.toml") as p:
            return parse_scenario(read_toml(p), source=f"scenario {text}")
    path = Path(text)
    if not path.exists() and path.suffix != ".toml":
        raise SpecError(
            f"scenario {text!r}: neither a built-in ({', '.join(scenario_names())}) nor a file"
        )
    return parse_scenario(read_toml(path), source=str(path))
