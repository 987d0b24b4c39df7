"""Simulating one chunk of a design: the work a local process or a Dask worker does.

Everything here is importable on a worker and returns plain, picklable data: the chunk's time
series as Arrow IPC bytes, its scenario files as text and the reasons of its failed runs. A run
that fails never takes the others of its chunk down: a batch that raises is rerun one scenario
at a time to find the culprit.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from cranesense.doe.layout import PARTS, SCENARIOS, part_stem, run_name, write_bytes
from cranesense.doe.space import DEFAULT_TROLLEY_POSITION
from cranesense.physics.model import PORTAL_CHANNELS
from cranesense.physics.simulation import RunResult, nominal_wheel_loads, payload_mass
from cranesense.scenario import ramp_scenario, scenario_toml
from cranesense.spec import WHEELS, CraneSpec, Scenario, SpecError

MODELS: tuple[str, ...] = ("reduced", "prototype")
"""``reduced``: the reduced-order model; ``prototype``: the MuJoCo digital prototype."""
RUN = "run"
CONSTANT_COLUMNS: tuple[str, ...] = ("payload_mass", "wind_direction")
"""Added to a model's channels as in a ``cranesense simulate`` run file."""
INPUT_CHANNELS: tuple[str, ...] = (
    "wind_speed",
    "payload_mass",
    "trolley_torque",
    "gantry_torque",
    "hoist_torque",
    "hoist_speed",
    "trolley_speed",
    "gantry_speed",
    "theta",
    "phi",
    "rope_length",
    "wind_direction",
)
"""The paper's Table 1 external inputs, as time-series columns."""
OUTPUT_CHANNELS: tuple[str, ...] = (
    *(f"wheel_load_{w}" for w in WHEELS),
    "lateral_offset",
    "vertical_lift",
)
"""The six outputs of the surrogate: four wheel loads, lateral offset, vertical lift."""
GANTRY_CHANNELS: tuple[str, ...] = PORTAL_CHANNELS
"""The portal's outputs (corner loads and lifts, tilt, sway, stability margin): in a dataset
whose model simulated the portal (the reduced model on a crane with one)."""


class ModelUnavailable(RuntimeError):
    """The chosen model cannot be loaded here; one line for the user."""


@dataclass(frozen=True)
class RunOptions:
    """How a design point becomes a scenario (:func:`cranesense.scenario.ramp_scenario`)."""

    duration: float = 10.0
    output_rate: float = 50.0
    turbulence: str = "paper"
    intensity: float = 0.1
    ramp: float = 3.0

    def to_json(self) -> dict[str, Any]:
        return {
            "duration": self.duration,
            "output_rate": self.output_rate,
            "turbulence": self.turbulence,
            "intensity": self.intensity,
            "ramp": self.ramp,
        }


@dataclass(frozen=True)
class ChunkTask:
    """Runs to simulate together: their numbers and design points, the crane, the model."""

    runs: tuple[int, ...]
    points: tuple[dict[str, float | int], ...]
    crane: CraneSpec
    model: str
    options: RunOptions
    design: str = ""
    folder: str | None = None
    """The dataset folder, when the worker shares this machine's disk: it writes its own
    files there and sends back only their summary."""


@dataclass
class ChunkResult:
    """What a chunk gives back: the time series of its good runs and why the others failed."""

    runs: tuple[int, ...]
    failed: dict[int, str] = field(default_factory=dict)
    nominal: dict[int, dict[str, float]] = field(default_factory=dict)
    scenarios: dict[int, str] = field(default_factory=dict)
    data: bytes | None = None
    data_file: str | None = None
    samples: int = 0
    seconds: float = 0.0

    def save(self, folder: Path) -> ChunkResult:
        """Write the scenario files and the time-series part into the dataset ``folder``;
        returns the result without them, ``data_file`` naming the part."""
        for run, text in self.scenarios.items():
            (folder / SCENARIOS / f"{run_name(run)}.toml").write_text(text)
        data_file = self.data_file
        if self.data is not None:
            data_file = f"{part_stem(self.runs)}.arrow"
            write_bytes(folder / PARTS / data_file, self.data, durable=False)
        return ChunkResult(
            self.runs, self.failed, self.nominal, {}, None, data_file, self.samples, self.seconds
        )


def point_scenario(run: int, point: dict[str, float | int], options: RunOptions) -> Scenario:
    """The scenario of a design point: the paper's torque ramp in a gusty wind."""
    return ramp_scenario(
        wind_speed=float(point["wind_speed"]),
        torque=float(point["trolley_torque"]),
        payload_mass=float(point["payload_mass"]),
        direction=float(point["wind_direction"]),
        duration=options.duration,
        turbulence=options.turbulence,
        intensity=options.intensity,
        seed=int(point["seed"]),
        ramp=options.ramp,
        rope_length=float(point["rope_length"]),
        output_rate=options.output_rate,
        name=run_name(run),
        # a point of a design made before the trolley position was a factor: mid-span
        trolley_position=float(point.get("trolley_position", DEFAULT_TROLLEY_POSITION)),
    )


def model_function(model: str) -> Callable[[list[Scenario], CraneSpec], list[RunResult]]:
    """The batch simulator of ``model``; raises :class:`ModelUnavailable` if it cannot load."""
    if model == "reduced":
        from cranesense.physics.simulation import simulate_batch

        def reduced(scenarios: list[Scenario], crane: CraneSpec) -> list[RunResult]:
            return simulate_batch(scenarios, crane, raise_on_failure=False)

        return reduced
    if model == "prototype":
        try:
            module = importlib.import_module("cranesense.prototype")
            batch = module.simulate_batch
        except (ImportError, AttributeError) as exc:
            raise ModelUnavailable(
                f"--model prototype: the MuJoCo digital prototype is not available here ({exc})"
            ) from None

        # a diverged run comes back as NaN, not as an exception, where the prototype offers it
        extra = (
            {"raise_on_failure": False}
            if "raise_on_failure" in inspect.signature(batch).parameters
            else {}
        )

        def prototype(scenarios: list[Scenario], crane: CraneSpec) -> list[RunResult]:
            return batch(scenarios, crane, threads=1, **extra)

        return prototype
    raise ModelUnavailable(f"--model {model!r}: unknown model (one of {', '.join(MODELS)})")


def model_digest(model: str) -> str:
    """SHA-256 (16 hex digits) of the model's source files: a changed model is another one.

    The prototype shares the wind and the drive with the reduced model: both count for it.
    """
    packages = ["cranesense.physics"] + (["cranesense.prototype"] if model == "prototype" else [])
    h = hashlib.sha256()
    for package in packages:
        spec = importlib.util.find_spec(package)
        if spec is None or not spec.submodule_search_locations:
            return "unavailable"
        for folder in spec.submodule_search_locations:
            for path in sorted(Path(folder).rglob("*.py")):
                h.update(path.read_bytes())
    return h.hexdigest()[:16]


def worker_identity(model: str) -> dict[str, str]:
    """What a worker must share with the client for its runs to be the client's."""
    import cranesense

    return {"cranesense": cranesense.__version__, "model_digest": model_digest(model)}


def simulate_runs(model: str, scenarios: list[Scenario], crane: CraneSpec) -> list[RunResult]:
    """Simulate a batch with ``model`` (the one place a chunk calls a model)."""
    return model_function(model)(scenarios, crane)


def run_chunk(task: ChunkTask) -> ChunkResult:
    """Simulate a chunk; never raises for a failing run (it is reported in ``failed``)."""
    start = time.perf_counter()
    out = ChunkResult(runs=task.runs)
    built: list[tuple[int, Scenario]] = []
    crane = f"<{task.crane.name}, spec hash {task.crane.spec_hash()[:12]}>"
    for run, point in zip(task.runs, task.points, strict=True):
        try:
            sc = point_scenario(run, point, task.options)
        except SpecError as exc:
            out.failed[run] = f"bad scenario: {exc}"
            out.nominal[run] = {w: math.nan for w in WHEELS}
            continue
        built.append((run, sc))
        out.scenarios[run] = scenario_toml(sc, _comment(task, run, point, crane))
    results = _simulate_isolating(task.model, [sc for _, sc in built], task.crane)
    good: list[tuple[int, RunResult]] = []
    for (run, sc), result in zip(built, results, strict=True):
        reason = _failure(result)
        if reason is not None:
            out.failed[run] = reason
            out.nominal[run] = _nominal(task.crane, sc)
            continue
        assert isinstance(result, RunResult)
        out.nominal[run] = {w: float(result.nominal_wheel_load[w]) for w in WHEELS}
        good.append((run, result))
    if good:
        table = _table(good, task.crane)
        out.samples = table.num_rows
        out.data = _ipc_bytes(table)
    out.seconds = time.perf_counter() - start
    return out.save(Path(task.folder)) if task.folder is not None else out


def _simulate_isolating(
    model: str, scenarios: list[Scenario], crane: CraneSpec
) -> list[RunResult | Exception]:
    if not scenarios:
        return []
    try:
        results = simulate_runs(model, scenarios, crane)
        if len(results) != len(scenarios):
            raise RuntimeError(f"the model returned {len(results)} of {len(scenarios)} runs")
        return list(results)
    except Exception as exc:
        if len(scenarios) == 1:
            return [exc]
    # one bad run must not cost the others: rerun the batch one scenario at a time
    return [r for sc in scenarios for r in _simulate_isolating(model, [sc], crane)]


def _nominal(crane: CraneSpec, scenario: Scenario) -> dict[str, float]:
    try:
        return nominal_wheel_loads(crane, scenario)
    except Exception:
        return {w: math.nan for w in WHEELS}


def _failure(result: RunResult | Exception) -> str | None:
    if isinstance(result, Exception):
        text = " ".join(str(result).split()) or "no message"
        return f"{type(result).__name__}: {text}"
    missing = [c for c in (*INPUT_CHANNELS, *OUTPUT_CHANNELS) if c not in result.channels]
    missing = [c for c in missing if c not in CONSTANT_COLUMNS]
    if missing:
        return f"the model gave no channel {', '.join(missing)}"
    bad = np.zeros(len(result.time), dtype=bool)
    for name, values in result.channels.items():
        if name in PORTAL_CHANNELS and np.isnan(values).all():
            continue  # a crane or model without the portal, not a diverged run
        bad |= ~np.isfinite(values)
    if bad.any():
        k = int(np.argmax(bad))
        return f"diverged at t = {float(result.time[k]):.3f} s (non-finite state)"
    return None


def _table(good: Sequence[tuple[int, RunResult]], crane: CraneSpec) -> pa.Table:
    names = list(good[0][1].channels)
    for run, result in good:
        if list(result.channels) != names:
            raise RuntimeError(f"{run_name(run)}: the model's channels differ between runs")
    lengths = [len(r.time) for _, r in good]
    columns: dict[str, np.ndarray] = {
        RUN: np.repeat(np.array([run for run, _ in good], dtype=np.int64), lengths)
    }
    # the portal's channels only where the model has the portal (the reduced model on a crane
    # with one; the prototype has none yet): NaN columns would only fill the dataset
    portal = crane.gantry.has_portal and good[0][1].model == "reduced"
    for name in names:
        if name in PORTAL_CHANNELS and not portal:
            continue
        columns[name] = np.concatenate(
            [np.asarray(r.channels[name], dtype=np.float64) for _, r in good]
        )
    constants = {
        "payload_mass": [payload_mass(crane, r.scenario) for _, r in good],
        "wind_direction": [r.scenario.wind.direction for _, r in good],
    }
    for name, values in constants.items():
        if name not in columns:
            columns[name] = np.repeat(np.array(values, dtype=np.float64), lengths)
    return pa.table(columns)


def _ipc_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    with pa.ipc.new_file(sink, table.schema) as writer:
        writer.write_table(table)
    return sink.getvalue().to_pybytes()


def _comment(task: ChunkTask, run: int, point: dict[str, float | int], crane: str) -> str:
    values = ", ".join(f"{k} = {v!r}" for k, v in point.items())
    return (
        f"cranesense doe: run {run} of design {task.design!r}, model {task.model}\n"
        f"design point (SI): {values}\n"
        f"re-simulate alone: cranesense simulate {run_name(run)}.toml --crane {crane}"
    )
