"""Scenarios as TOML text, in the form :func:`cranesense.spec.load_scenario` reads back."""

from __future__ import annotations

import math
from typing import Any

import tomli_w

from cranesense.spec import Scenario


def scenario_toml(scenario: Scenario, comment: str = "") -> str:
    """The scenario as a TOML document, profiles on one line each.

    Parameters
    ----------
    scenario
        Any scenario.
    comment
        Put at the top as ``#`` lines.

    Returns
    -------
    str
        TOML that parses back to an equal scenario (floats are written exactly).
    """
    # TOML has no null: an unset optional value is simply left out
    data = _without_none(scenario.model_dump(mode="json"))
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    lines += _pairs({k: v for k, v in data.items() if not isinstance(v, dict)})
    for section, table in data.items():
        if isinstance(table, dict):
            lines += _table(section, table)
    return "\n".join(lines) + "\n"


def _table(name: str, table: dict[str, Any]) -> list[str]:
    flat = {k: v for k, v in table.items() if not isinstance(v, dict)}
    lines = ["", f"[{name}]", *_pairs(flat)] if flat else []
    for key, sub in table.items():
        if isinstance(sub, dict) and sub:
            lines += _table(f"{name}.{key}", sub)
    return lines


def _pairs(values: dict[str, Any]) -> list[str]:
    return [f"{key} = {_literal(value)}" for key, value in values.items()]


def _literal(value: Any) -> str:
    # tomli_w writes every array over several lines: profiles read better inline
    if isinstance(value, list):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    if isinstance(value, float) and math.isfinite(value):
        return repr(value)  # shortest text that reads back to the same float, valid TOML
    return tomli_w.dumps({"v": value})[len("v = ") :].strip()


def _without_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_without_none(v) for v in value]
    return value
