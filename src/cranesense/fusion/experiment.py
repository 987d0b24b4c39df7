"""The settlement experiment behind ``cranesense fusion-eval``: plant with a fault against the
nominal model, and what each estimator makes of it.

Three wheel-load estimates are scored against the plant's true loads, as the mean absolute error
over the four wheels relative to the nominal wheel load (level track, declared gate):

- physics model alone: the nominal reduced model run on the declared moves (same commands and
  gusts, level track, declared gate, the spec's crane), without measurement feedback;
- surrogate alone: the surrogate trained on the nominal crane, fed the same filtered inputs as
  the loop, never corrected or retrained;
- fused: :class:`~cranesense.fusion.loop.Fusion`'s estimate.

The gap sensors alone (``-k gap``, filtered) are reported too. SI units; times in plant seconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cranesense.fusion.loop import Event, Fusion, FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.scenario import PlantFaults
from cranesense.spec import CraneSpec
from cranesense.surrogate import Stepper, SurrogateRegressor


@dataclass
class ExperimentResult:
    """Per-cycle errors (fractions of the nominal wheel load) and the loop's events."""

    label: str
    onset: float
    cycle_time: np.ndarray
    physics: np.ndarray
    surrogate: np.ndarray
    fused: np.ndarray
    gaps: np.ndarray
    window_error: np.ndarray
    epsilon: float
    events: list[Event]
    faulty: np.ndarray
    latency: np.ndarray
    retrain_latency: np.ndarray
    wall_time: float
    summary: dict = field(default_factory=dict)

    def first(self, kind: str) -> float | None:
        for e in self.events:
            if e.kind == kind and e.time >= self.onset:
                return e.time
        return None


def _mean_after(t: np.ndarray, err: np.ndarray, mask: np.ndarray, start: float) -> float:
    sel = mask & (t >= start)
    return float(np.mean(err[sel])) if sel.any() else math.nan


def run_experiment(
    model: SurrogateRegressor,
    crane: CraneSpec,
    faults: PlantFaults,
    duration: float = 600.0,
    seed: int = 0,
    config: FusionConfig | None = None,
    history: tuple[list[np.ndarray], list[np.ndarray]] | None = None,
    speed: float = 10.0,
    gate_mass: float = 20000.0,
    progress: Callable[[float], None] | None = None,
) -> ExperimentResult:
    """Run the plant with ``faults`` for ``duration`` s through the loop.

    Parameters
    ----------
    speed
        Plant seconds per wall-clock second (0: as fast as possible). The retraining runs in
        wall-clock time beside the loop, so this sets how much plant time it spans.
    """
    config = config or FusionConfig()
    plant = Plant(
        crane, faults, gate_mass=gate_mass, model_rate=float(model.sample_rate_), seed=seed
    )
    run = plant.run(duration)
    fusion = Fusion(model, crane, config, history)
    alone = Stepper(model)
    n = run.time.size
    fused = np.empty((n, 4))
    sur = np.empty((n, 4))
    gaps = np.empty((n, 4))
    werr = np.empty(n)
    lat = np.empty(n)
    busy = np.zeros(n, dtype=bool)
    start = time.perf_counter()
    for j, sample in enumerate(run.samples()):
        if speed > 0:
            ahead = (sample.time - run.time[0]) / speed - (time.perf_counter() - start)
            if ahead > 0:
                time.sleep(ahead)
        t0 = time.perf_counter()
        est = fusion.update(sample)
        lat[j] = time.perf_counter() - t0
        busy[j] = fusion.retraining
        if sample.new_move:
            alone.reset()
        sur[j] = alone.update(fusion.last_inputs)[:4]
        fused[j] = est.wheel_loads
        gaps[j] = est.physics
        werr[j] = est.window_error
        if progress is not None and j % 500 == 0:
            progress(j / n)
    wall = time.perf_counter() - start
    fusion.close()

    def err(est: np.ndarray) -> np.ndarray:
        return np.mean(np.abs(est - run.truth) / run.nominal, axis=1)

    per_cycle = round(config.cycle * run.rate)
    k = n // per_cycle

    def cyc(a: np.ndarray) -> np.ndarray:
        return a[: k * per_cycle].reshape(k, per_cycle).mean(axis=1)

    res = ExperimentResult(
        label=faults.label(),
        onset=faults.onset,
        cycle_time=run.time[: k * per_cycle : per_cycle] + config.cycle,
        physics=cyc(err(run.physics)),
        surrogate=cyc(err(sur)),
        fused=cyc(err(fused)),
        gaps=cyc(err(gaps)),
        window_error=werr[per_cycle - 1 : k * per_cycle : per_cycle],
        epsilon=config.epsilon,
        events=list(fusion.events),
        faulty=cyc(run.faulty.astype(float)) > 0.5,
        latency=lat[~busy],
        retrain_latency=lat[busy],
        wall_time=wall,
    )
    res.summary = summarize(res, faults)
    return res


def summarize(res: ExperimentResult, faults: PlantFaults) -> dict:
    """The ``--json`` figures: errors after the swap, detection and swap times, false alarms."""
    detected = res.first("drift")
    swapped = res.first("swapped")
    accepted = res.first("accepted")
    false_alarms = sum(
        1 for e in res.events if e.kind == "drift" and (not faults.mechanical or e.time < res.onset)
    )
    t = res.cycle_time
    mask = res.faulty if faults.mechanical else np.ones_like(res.faulty)
    after = swapped if swapped is not None else res.onset
    over = (t > res.onset) & (res.window_error > res.epsilon)
    exceeded = float(t[over][0]) if over.any() else None
    out = {
        "fault": res.label,
        "scored_from": after,
        "physics_error": _mean_after(t, res.physics, mask, after),
        "surrogate_error": _mean_after(t, res.surrogate, mask, after),
        "fused_error": _mean_after(t, res.fused, mask, after),
        "gap_sensor_error": _mean_after(t, res.gaps, mask, after),
        "fused_error_before_swap": _mean_after(
            t, res.fused, mask & (t < (swapped or math.inf)), res.onset
        ),
        "onset": res.onset,
        "exceeded_at": exceeded,
        "detected_at": detected,
        "retrained_at": accepted,
        "swapped_at": swapped,
        "false_alarms": false_alarms,
        "latency_p99_ms": float(np.percentile(res.latency, 99) * 1e3) if res.latency.size else None,
        "latency_p99_retraining_ms": (
            float(np.percentile(res.retrain_latency, 99) * 1e3)
            if res.retrain_latency.size
            else None
        ),
        "wall_time": res.wall_time,
        "events": [[e.time, e.kind, e.message] for e in res.events],
    }
    if out["physics_error"] and math.isfinite(out["physics_error"]):
        out["reduction_vs_physics"] = 1.0 - out["fused_error"] / out["physics_error"]
    return out


def plot_result(res: ExperimentResult, path: Path) -> Path:
    """Error over time of the three estimates with onset, detection, retraining and swap."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.2), constrained_layout=True)
    t = res.cycle_time
    ax.plot(t, 100 * res.physics, label="physics model alone", color="tab:red", lw=2.5)
    ax.plot(t, 100 * res.surrogate, label="surrogate alone", color="tab:orange", ls="--")
    ax.plot(t, 100 * res.gaps, label="gap sensors alone (-k gap)", color="tab:gray", lw=0.8)
    ax.plot(t, 100 * res.fused, label="fused (closed loop)", color="tab:blue", lw=1.6)
    marks = [
        ("fault onset", res.onset if res.onset > 0 else None, "k", "-"),
        ("drift detected", res.first("drift"), "tab:purple", "--"),
        ("retraining done", res.first("accepted"), "tab:green", ":"),
        ("model swapped", res.first("swapped"), "tab:blue", "--"),
    ]
    for name, when, colour, style in marks:
        if when is not None:
            ax.axvline(when, color=colour, ls=style, lw=1, label=f"{name} ({when:.0f} s)")
    ax.set_yscale("log")
    ax.set_xlabel("plant time [s]")
    ax.set_ylabel("wheel-load error [% of nominal]")
    ax.set_title(f"Data-model fusion: {res.label}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="center right", fontsize=7, ncol=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
