"""Helpers shared by the benchmark scripts: the machine's name, timing, varied scenarios."""

from __future__ import annotations

import platform
import time

import numpy as np

from cranesense.spec import load_scenario


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def varied(n: int, seed: int = 0) -> list:
    """n scenarios spread over the paper's input space (torque, load, wind, direction)."""
    rng = np.random.default_rng(seed)
    base = load_scenario("paper-hazard")
    out = []
    for i in range(n):
        torque = rng.uniform(7500, 13000)
        wind = rng.uniform(9.2, 35.0)
        out.append(
            base.replace(
                name=f"bench-{i}",
                seed=i,
                payload={
                    "mass": float(rng.choice([0.0, 20000.0])),
                    "rope_length": 8 + 8 * rng.random(),
                },
                trolley={"torque": [[0.0, 0.0], [3.0, torque], [10.0, torque]]},
                wind={
                    "mean_speed": [[0.0, 0.3 * wind], [3.0, wind], [10.0, wind]],
                    "direction": float(rng.uniform(0, 2 * np.pi)),
                    "turbulence": str(rng.choice(["paper", "kaimal", "davenport"])),
                    "intensity": float(rng.uniform(0.05, 0.2)),
                },
            )
        )
    return out


def best_of(repeat: int, fn) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)
