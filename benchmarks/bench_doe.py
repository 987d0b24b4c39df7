"""Throughput of dataset generation (``cranesense doe``) on one and two workers.

Writes a 256-run Latin hypercube (10 s runs at 50 Hz, the defaults) with 1 worker (this
process), 2 local processes and a Dask ``LocalCluster`` of 2 single-threaded worker processes
on 127.0.0.1, and prints runs per second for each and the scaling ratio from 1 to 2 workers
(target >= 1.7). Runs/s are end to end (simulation, part files, consolidation into
``timeseries.parquet``, manifest), from already started and warmed workers; the start-up is
printed apart. Checks that the three datasets are byte-identical.
Run: ``python benchmarks/bench_doe.py [--runs 256] [--repeat 1]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from common import cpu_name
from cranesense.doe.dataset import DatasetReport, generate_dataset
from cranesense.doe.designs import Design, make_design
from cranesense.doe.parallel import DaskCluster, Executor, InProcess, LocalPool
from cranesense.doe.runner import ChunkTask, RunOptions, run_chunk
from cranesense.spec import CraneSpec, load_crane


def measure(
    name: str,
    start: Callable[[], Executor],
    design: Design,
    crane: CraneSpec,
    repeat: int,
    scratch: Path,
) -> tuple[float, float, Path, DatasetReport]:
    """Best end-to-end runs/s over ``repeat`` datasets, the start-up time, the last dataset
    and the best run's report."""
    warm = ChunkTask((0,), (design.point(0),), crane, "reduced", RunOptions(duration=0.5))
    t0 = time.perf_counter()
    with start() as ex:
        # imports and compiled kernels in every worker, before the clock runs
        if isinstance(ex, LocalPool):
            ex.warm_up(run_chunk, warm)
        elif isinstance(ex, DaskCluster):
            list(ex.map_unordered(run_chunk, [warm] * ex.slots))
        else:
            run_chunk(warm)
        startup = time.perf_counter() - t0
        best, best_report = 0.0, None
        for k in range(repeat):
            out = scratch / f"{name}-{k}"
            report: DatasetReport = generate_dataset(out, design, crane, executor=ex)
            if report.runs / report.wall_time > best:
                best, best_report = report.runs / report.wall_time, report
            if k < repeat - 1:
                shutil.rmtree(out)
    assert best_report is not None
    return best, startup, out, best_report


def dask_local(workers: int) -> Callable[[], Executor]:
    from distributed import LocalCluster

    class _Cluster(DaskCluster):
        def __enter__(self) -> DaskCluster:
            self._cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            )
            self.address = self._cluster.scheduler_address
            return super().__enter__()

        def __exit__(self, *exc: object) -> None:
            super().__exit__(*exc)
            self._cluster.close()

    return lambda: _Cluster("", timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    crane = load_crane()
    design = make_design("lhs", crane, runs=args.runs, seed=0)
    load = os.getloadavg()
    print(f"{cpu_name()}, {os.cpu_count()} cores, load average {load[0]:.2f} before the start")
    print(f"{args.runs}-run LHS, 10 s runs at 50 Hz, reduced model, best of {args.repeat}")
    modes: dict[str, Callable[[], Executor]] = {
        "1 worker (this process)": InProcess,
        "2 local processes": lambda: LocalPool(2),
        "Dask LocalCluster, 2 workers": dask_local(2),
    }
    scratch = Path(tempfile.mkdtemp(prefix="bench-doe-"))
    rates: dict[str, float] = {}
    outs: list[Path] = []
    reports: list[DatasetReport] = []
    try:
        for name, start in modes.items():
            rate, startup, out, report = measure(
                name.split()[0], start, design, crane, args.repeat, scratch
            )
            rates[name] = rate
            outs.append(out)
            reports.append(report)
            print(f"  {name:30s} {rate:7.1f} runs/s   (start-up {startup:.1f} s)")
        one, *others = list(rates.values())
        print(f"scaling 1 -> 2 local processes: {others[0] / one:.2f}x (target >= 1.7x)")
        print(f"scaling 1 -> 2 Dask workers:    {others[1] / one:.2f}x")
        # what two idle cores would allow: the consolidation at the end does not parallelise
        total = reports[0].wall_time
        serial = total - reports[0].simulate_time
        bound = total / ((total - serial) / 2 + serial)
        print(
            f"serial part of the 1-worker run (consolidation, manifest): {serial:.2f} of "
            f"{total:.2f} s -> at most {bound:.2f}x on 2 idle cores"
        )
        same = all(
            (outs[0] / f).read_bytes() == (o / f).read_bytes()
            for o in outs[1:]
            for f in ("timeseries.parquet", "design.parquet")
        )
        print(f"datasets byte-identical: {same}")
        load = os.getloadavg()
        print(f"load average {load[0]:.2f} at the end (other work on the machine skews the ratio)")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
