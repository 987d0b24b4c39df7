"""Writing small training datasets in the format of docs/dataset.md, from the reduced model.

Stands in for ``cranesense doe`` in the surrogate's tests (and, with many runs, for a quick LHS).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cranesense.physics.simulation import simulate_batch
from cranesense.scenario.ramps import ramp_scenario
from cranesense.spec import WHEELS, CraneSpec, load_crane

FACTORS = ("trolley_torque", "payload_mass", "wind_speed", "wind_direction", "rope_length")


def lhs(n: int, bounds: dict[str, tuple[float, float]], seed: int) -> dict[str, np.ndarray]:
    """A Latin hypercube of ``n`` points over ``bounds``."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, (lo, hi) in bounds.items():
        u = (rng.permutation(n) + rng.random(n)) / n
        out[name] = lo + (hi - lo) * u
    return out


def write_dataset(
    folder: Path,
    design: dict[str, np.ndarray],
    duration: float = 4.0,
    output_rate: float = 25.0,
    crane: CraneSpec | None = None,
    seed: int = 0,
) -> Path:
    """Simulate one ramp run per design row and write the three dataset files."""
    crane = crane or load_crane()
    folder.mkdir(parents=True, exist_ok=True)
    n = len(design["trolley_torque"])
    seeds = seed * 100_000 + np.arange(n)
    scenarios = [
        ramp_scenario(
            float(design["wind_speed"][i]),
            float(design["trolley_torque"][i]),
            float(design["payload_mass"][i]),
            direction=float(design["wind_direction"][i]),
            duration=duration,
            seed=int(seeds[i]),
            rope_length=float(design["rope_length"][i]),
            output_rate=output_rate,
            ramp=min(3.0, duration / 2),
            trolley_position=float(design.get("trolley_position", np.zeros(n))[i]),
        )
        for i in range(n)
    ]
    results = simulate_batch(scenarios, crane)
    cols: dict[str, list[np.ndarray]] = {}
    for i, r in enumerate(results):
        k = r.time.size
        cols.setdefault("run", []).append(np.full(k, i, dtype=np.int64))
        for name, v in r.channels.items():
            cols.setdefault(name, []).append(v)
        cols.setdefault("payload_mass", []).append(np.full(k, design["payload_mass"][i]))
        cols.setdefault("wind_direction", []).append(np.full(k, design["wind_direction"][i]))
    pq.write_table(
        pa.table({k: np.concatenate(v) for k, v in cols.items()}), folder / "timeseries.parquet"
    )
    drow: dict[str, np.ndarray] = {"run": np.arange(n, dtype=np.int64)}
    drow |= {f: np.asarray(design[f], dtype=np.float64) for f in FACTORS}
    drow["seed"] = seeds
    for j, w in enumerate(WHEELS):
        drow[f"nominal_wheel_load_{w}"] = np.array([r.nominal_wheel_load[w] for r in results])
        assert j < 4
    drow["status"] = np.array(["ok"] * n)
    pq.write_table(pa.table(drow), folder / "design.parquet")
    manifest = {
        "format": 1,
        "complete": True,
        "design": {"name": "lhs", "options": {}},
        "runs": n,
        "failed": [],
        "seed": seed,
        "model": "reduced",
        "crane": crane.name,
        "spec_hash": crane.spec_hash(),
        "crane_spec": crane.values(),
        "output_rate": output_rate,
        "duration": duration,
        "versions": {},
        "created": "test",
    }
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return folder


PAPER_BOUNDS = {
    "trolley_torque": (7500.0, 13000.0),
    "payload_mass": (0.0, 20000.0),
    "wind_speed": (9.2, 35.0),
    "wind_direction": (0.0, 2 * np.pi),
    "rope_length": (8.0, 16.0),
}
