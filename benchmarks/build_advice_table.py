"""Rebuild the advice table shipped with the package for the preset crane, and time it.

The table is keyed by the crane's physics and limits: after a change to the preset's physics
(``spec_hash``) or its safety limits, rebuild it (about 25 minutes of one core) with

    python benchmarks/build_advice_table.py
"""

from __future__ import annotations

import time
from importlib import resources

from cranesense.advisory.table import build_table
from cranesense.spec import load_crane

if __name__ == "__main__":
    crane = load_crane()
    t0 = time.perf_counter()

    def report(done: float) -> None:
        print(f"{done:.0%} after {time.perf_counter() - t0:.0f} s", flush=True)

    table = build_table(crane, progress=report)
    target = resources.files("cranesense.advisory") / "tables" / f"{crane.name}.npz"
    with resources.as_file(target) as path:
        table.save(path)
    print(f"wrote {target} in {time.perf_counter() - t0:.0f} s")
