"""The cranesense run file: a :class:`RunResult` as columns plus metadata, and back.

Columns (a contract): every channel of :attr:`RunResult.channels`, in its order, then the
constant columns ``payload_mass`` [kg] (gate + lifting beam) and ``wind_direction`` [rad].
Metadata keys (strings; JSON where noted): ``cranesense.version``, ``cranesense.model``,
``cranesense.solver``, ``cranesense.crane`` (JSON model dump with provenance),
``cranesense.spec_hash``, ``cranesense.scenario`` (JSON model dump) and
``cranesense.nominal_wheel_load`` (JSON, wheel -> N); ``RunResult.extra`` entries go under
``cranesense.extra.<key>``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

import cranesense
from cranesense.physics.simulation import RunResult, payload_mass
from cranesense.spec import WHEELS, CraneSpec, Scenario, SpecError, parse_scenario
from cranesense.spec.loading import format_validation_error
from cranesense.store import RunFileError, read_run, write_run

VERSION_KEY = "cranesense.version"
MODEL_KEY = "cranesense.model"
SOLVER_KEY = "cranesense.solver"
CRANE_KEY = "cranesense.crane"
SPEC_HASH_KEY = "cranesense.spec_hash"
SCENARIO_KEY = "cranesense.scenario"
NOMINAL_KEY = "cranesense.nominal_wheel_load"
EXTRA_PREFIX = "cranesense.extra."
METADATA_KEYS: tuple[str, ...] = (
    VERSION_KEY,
    MODEL_KEY,
    SOLVER_KEY,
    CRANE_KEY,
    SPEC_HASH_KEY,
    SCENARIO_KEY,
    NOMINAL_KEY,
)
"""Metadata every run file has."""

CONSTANT_COLUMNS: tuple[str, ...] = ("payload_mass", "wind_direction")
"""Columns added to the simulated channels, constant over a run."""
ASSESS_COLUMNS: tuple[str, ...] = (
    "time",
    *(f"wheel_load_{w}" for w in WHEELS),
    "lateral_offset",
    "vertical_lift",
)
"""Columns the safety assessment needs."""


def to_file_data(result: RunResult) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The columns and metadata of a run file for `result`.

    Parameters
    ----------
    result : RunResult
        A finished run.

    Returns
    -------
    channels : dict[str, np.ndarray]
        The run's channels, then ``payload_mass`` and ``wind_direction``.
    metadata : dict[str, str]
        The keys of :data:`METADATA_KEYS`, plus ``cranesense.extra.*``.
    """
    channels = {name: np.asarray(v, dtype=np.float64) for name, v in result.channels.items()}
    n = len(result.channels["time"])
    constants = {
        "payload_mass": payload_mass(result.crane, result.scenario),
        "wind_direction": result.scenario.wind.direction,
    }
    for name, value in constants.items():
        channels.setdefault(name, np.full(n, float(value)))
    metadata = {
        VERSION_KEY: cranesense.__version__,
        MODEL_KEY: result.model,
        SOLVER_KEY: result.solver,
        CRANE_KEY: json.dumps(result.crane.model_dump(mode="json")),
        SPEC_HASH_KEY: result.crane.spec_hash(),
        SCENARIO_KEY: json.dumps(result.scenario.model_dump(mode="json")),
        NOMINAL_KEY: json.dumps({w: float(result.nominal_wheel_load[w]) for w in WHEELS}),
    }
    for key, value in result.extra.items():
        metadata[f"{EXTRA_PREFIX}{key}"] = str(value)
    return channels, metadata


def save_result(path: str | os.PathLike[str], result: RunResult) -> Path:
    """Write `result` as a run file (atomically); returns the path."""
    channels, metadata = to_file_data(result)
    return write_run(path, channels, metadata)


@dataclass(frozen=True)
class RunFile:
    """A run file read back: its columns, metadata and the crane it ran on.

    Attributes
    ----------
    path : Path
        Where it was read from.
    channels : dict[str, np.ndarray]
        Every column, in file order.
    metadata : dict[str, str]
        Every metadata entry.
    crane : CraneSpec
        The crane, rebuilt from ``cranesense.crane``.
    nominal_wheel_load : dict[str, float]
        Static wheel loads [N], per wheel.
    """

    path: Path
    channels: dict[str, np.ndarray]
    metadata: dict[str, str]
    crane: CraneSpec
    nominal_wheel_load: dict[str, float]
    _raw_scenario: dict[str, Any] = field(repr=False)

    @property
    def scenario_name(self) -> str:
        """The scenario's name (no validation of the rest)."""
        return str(self._raw_scenario.get("name", "?"))

    def scenario(self) -> Scenario:
        """The scenario, validated; :class:`RunFileError` if it no longer validates."""
        source = f"{self.path}: metadata {SCENARIO_KEY}"
        try:
            return parse_scenario(_unwrap_profiles(self._raw_scenario), source=source)
        except SpecError as exc:
            raise RunFileError(str(exc)) from None

    def to_result(self) -> RunResult:
        """The run as a :class:`RunResult` (its channels include the constant columns)."""
        n = len(EXTRA_PREFIX)
        extra = {k[n:]: v for k, v in self.metadata.items() if k.startswith(EXTRA_PREFIX)}
        return RunResult(
            channels=dict(self.channels),
            crane=self.crane,
            scenario=self.scenario(),
            nominal_wheel_load=dict(self.nominal_wheel_load),
            solver=self.metadata[SOLVER_KEY],
            model=self.metadata[MODEL_KEY],
            extra=extra,
        )


def load_run(path: str | os.PathLike[str]) -> RunFile:
    """Read a run file and rebuild its crane and nominal wheel loads.

    Raises
    ------
    RunFileError
        If the file is not a run file, lacks a metadata key or an assessment column, or
        its metadata does not parse. The message is one line naming the file.
    """
    source = Path(path)
    channels, metadata = read_run(source)
    missing = [k for k in METADATA_KEYS if k not in metadata]
    if missing:
        raise RunFileError(f"{source}: not a cranesense run, metadata lacks {missing}")
    absent = [c for c in ASSESS_COLUMNS if c not in channels]
    if absent:
        raise RunFileError(f"{source}: run file lacks column(s) {absent}")
    crane_data = _json(source, metadata, CRANE_KEY, dict)
    try:
        crane = CraneSpec.model_validate(crane_data)
    except ValidationError as exc:
        message = format_validation_error(f"{source}: metadata {CRANE_KEY}", exc, crane_data)
        raise RunFileError(message) from None
    nominal = _nominal(source, _json(source, metadata, NOMINAL_KEY, dict))
    scenario = _json(source, metadata, SCENARIO_KEY, dict)
    return RunFile(source, channels, metadata, crane, nominal, scenario)


def load_result(path: str | os.PathLike[str]) -> RunResult:
    """Read a run file back into a :class:`RunResult`; :class:`RunFileError` on a bad file."""
    return load_run(path).to_result()


def _json(source: Path, metadata: dict[str, str], key: str, kind: type) -> Any:
    try:
        value = json.loads(metadata[key])
    except json.JSONDecodeError as exc:
        raise RunFileError(f"{source}: metadata {key} is not valid JSON ({exc.msg})") from None
    if not isinstance(value, kind):
        raise RunFileError(
            f"{source}: metadata {key} must be a JSON {kind.__name__}, got {type(value).__name__}"
        )
    return value


def _nominal(source: Path, data: dict[str, Any]) -> dict[str, float]:
    if sorted(data) != sorted(WHEELS):
        raise RunFileError(
            f"{source}: metadata {NOMINAL_KEY} has wheels {sorted(data)}, expected {list(WHEELS)}"
        )
    out = {}
    for w in WHEELS:
        value = data[w]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RunFileError(f"{source}: metadata {NOMINAL_KEY}[{w}] = {value!r} is not a number")
        out[w] = float(value)
    return out


def _unwrap_profiles(data: Any) -> Any:
    """Turn dumped profiles ``{"points": [...]}`` back into the ``[[t, v], ...]`` of a file."""
    if isinstance(data, dict):
        if set(data) == {"points"}:
            return data["points"]
        return {k: _unwrap_profiles(v) for k, v in data.items()}
    return data
