"""Scoring a surrogate on held-out runs: R^2, RMSE, max error, lift-off detection, MC coverage.

R^2 on the wheel loads is computed over all samples of the runs scored, so it also credits the
network for knowing the static load of each payload; ``r2_dynamic`` scores only the change from
the run's nominal load, which is what the safety criteria look at. A model with the portal's
corner loads is scored on them the same way, its ``r2_dynamic`` (and errors relative to
nominal) taken from the run's first sample: the crane at rest with the trolley at its start,
whose static corner loads the dataset does not list. The pooled figures stay those of the six
trolley outputs; ``pooled["corners"]`` sums up the corners.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cranesense.surrogate.dataset import Dataset
from cranesense.surrogate.features import (
    CORNER_OUTPUTS,
    DEFAULT_LIFT_TOLERANCE,
    EVENT_OUTPUTS,
    OUTPUTS,
    WHEEL_OUTPUTS,
)
from cranesense.surrogate.training import SurrogateRegressor

LIFTOFF_MARGIN = 0.05
"""A predicted wheel load at or below this fraction of nominal counts as a predicted lift-off."""


def r2_score(y: np.ndarray, p: np.ndarray) -> float:
    """Coefficient of determination; NaN for a constant target."""
    sst = float(((y - y.mean()) ** 2).sum())
    if sst == 0.0:
        return float("nan")
    return 1.0 - float(((y - p) ** 2).sum()) / sst


def _basic(y: np.ndarray, p: np.ndarray) -> dict[str, float]:
    err = p - y
    return {"rmse": float(np.sqrt(np.mean(err**2))), "max_error": float(np.max(np.abs(err)))}


@dataclass
class RunTrace:
    """One scored run, for plots: time, actual, prediction and the MC band ``(T, outputs)``."""

    run: int
    time: np.ndarray
    actual: np.ndarray
    predicted: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None
    score: float
    outputs: tuple[str, ...] = OUTPUTS


@dataclass
class Evaluation:
    """Metrics of a model on a set of runs (see :func:`evaluate`)."""

    scope: str
    runs: list[int]
    outputs: dict[str, dict[str, Any]]
    pooled: dict[str, Any]
    events: dict[str, Any]
    traces: dict[str, RunTrace] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "scope": self.scope,
            "n_runs": len(self.runs),
            "outputs": self.outputs,
            "pooled": self.pooled,
            "events": self.events,
            "worst_run": self.traces["worst"].run if "worst" in self.traces else None,
            "median_run": self.traces["median"].run if "median" in self.traces else None,
        }


def evaluate(
    model: SurrogateRegressor,
    dataset: Dataset,
    runs: np.ndarray | None = None,
    scope: str = "held-out runs",
    mc_samples: int = 30,
    level: float = 0.95,
    seed: int = 0,
) -> Evaluation:
    """Score ``model`` on ``runs`` of ``dataset`` (default: the model's held-out runs).

    Parameters
    ----------
    mc_samples
        Monte-Carlo dropout draws for the prediction band (0: no band, no coverage).
    level
        Nominal coverage of the band.
    """
    dataset = model.usable_runs(dataset)
    runs = model.split_.test if runs is None else np.asarray(runs, dtype=np.int64)
    # a run that reaches a buffer at once has nothing left to score once cut there
    runs = runs[np.isin(runs, dataset.runs)]
    xs = dataset.arrays(model.features_, runs)
    names = tuple(model.outputs_)
    ys = dataset.arrays(names, runs)
    ps = model.predict(xs)
    bands = model.predict_interval(xs, mc_samples, level, seed) if mc_samples > 0 else None
    nominal = dataset.nominal[dataset.index(runs)]
    y_all, p_all = np.concatenate(ys), np.concatenate(ps)
    outputs: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(names):
        m: dict[str, Any] = _basic(y_all[:, j], p_all[:, j])
        m["r2"] = None if name in EVENT_OUTPUTS else r2_score(y_all[:, j], p_all[:, j])
        if name in WHEEL_OUTPUTS or name in CORNER_OUTPUTS:
            if name in WHEEL_OUTPUTS:
                base = [float(n[j]) for n in nominal]
            else:
                base = [float(y[0, j]) for y in ys]
            d_y = np.concatenate([y[:, j] - n for y, n in zip(ys, base, strict=True)])
            d_p = np.concatenate([p[:, j] - n for p, n in zip(ps, base, strict=True)])
            rel = np.concatenate(
                [(p[:, j] - y[:, j]) / n for y, p, n in zip(ys, ps, base, strict=True)]
            )
            m["r2_dynamic"] = r2_score(d_y, d_p)
            m["rmse_rel_nominal"] = float(np.sqrt(np.mean(rel**2)))
            m["max_error_rel_nominal"] = float(np.max(np.abs(rel)))
        if bands is not None:
            inside = np.concatenate(
                [
                    (b[1][:, j] <= y[:, j]) & (y[:, j] <= b[2][:, j])
                    for y, b in zip(ys, bands, strict=True)
                ]
            )
            m["coverage"] = float(inside.mean())
        outputs[name] = {k: m[k] for k in sorted(m, key=_order)}

    scaler = model.output_scaler_
    ys_s = scaler.transform(y_all)
    ps_s = scaler.transform(p_all)
    # pooled over the six trolley outputs, comparable with a model without the corners
    cols = [j for j, n in enumerate(names) if n in OUTPUTS and n not in EVENT_OUTPUTS]
    err_s = ys_s[:, : len(OUTPUTS)] - ps_s[:, : len(OUTPUTS)]
    sse = float(((ys_s[:, cols] - ps_s[:, cols]) ** 2).sum())
    sst = float(((ys_s[:, cols] - ys_s[:, cols].mean(axis=0)) ** 2).sum())
    pooled: dict[str, Any] = {
        "r2": 1.0 - sse / sst if sst > 0 else float("nan"),
        "r2_mean": float(np.nanmean([outputs[names[j]]["r2"] for j in cols])),
        "rmse": float(np.sqrt(np.mean(err_s**2))),
        "max_error": float(np.max(np.abs(err_s))),
        "units": "training range (min-max scaled)",
    }
    if bands is not None:
        pooled["coverage"] = float(np.mean([outputs[n]["coverage"] for n in OUTPUTS]))
        pooled["coverage_level"] = level
    corners = [n for n in CORNER_OUTPUTS if n in outputs]
    if corners:
        r2s = [outputs[n]["r2"] for n in corners]
        pooled["corners"] = {
            "r2_min": float(np.min(r2s)),
            "r2_mean": float(np.mean(r2s)),
            "r2_dynamic_min": float(np.min([outputs[n]["r2_dynamic"] for n in corners])),
        }

    tol = dataset.safety_value("vertical_lift_tolerance", DEFAULT_LIFT_TOLERANCE)
    events = _lift_events(ys, ps, runs, nominal, tol)

    score = np.array(
        [
            float(
                np.sqrt(np.mean((scaler.transform(y)[:, cols] - scaler.transform(p)[:, cols]) ** 2))
            )
            for y, p in zip(ys, ps, strict=True)
        ]
    )
    order = np.argsort(score)
    traces = {}
    for label, k in (("worst", int(order[-1])), ("median", int(order[len(order) // 2]))):
        band = bands[k] if bands is not None else (None, None, None)
        traces[label] = RunTrace(
            int(runs[k]),
            dataset.time[dataset.index(runs[k : k + 1])[0]],
            ys[k],
            ps[k],
            band[1],
            band[2],
            float(score[k]),
            names,
        )
    return Evaluation(scope, [int(r) for r in runs], outputs, pooled, events, traces)


def _order(key: str) -> int:
    keys = ("r2", "r2_dynamic", "rmse", "max_error", "rmse_rel_nominal", "max_error_rel_nominal")
    return keys.index(key) if key in keys else len(keys)


def _lift_events(
    ys: list[np.ndarray],
    ps: list[np.ndarray],
    runs: np.ndarray,
    nominal: np.ndarray,
    tolerance: float,
    margin: float = LIFTOFF_MARGIN,
) -> dict[str, Any]:
    """Lift-off per run, actual against predicted.

    Actual: a wheel load reaches zero (the wheel left the rail) or the vertical lift exceeds
    ``tolerance``. Predicted: a predicted wheel load falls to ``margin`` of its nominal value (a
    regression does not land on exactly zero) or the predicted lift exceeds ``tolerance``.
    """
    j = OUTPUTS.index("vertical_lift")  # the six trolley outputs come first in every model
    actual = np.array(
        [float(y[:, :4].min()) <= 0.0 or float(y[:, j].max()) > tolerance for y in ys]
    )
    predicted = np.array(
        [
            bool(np.any(p[:, :4] <= margin * n)) or float(p[:, j].max()) > tolerance
            for p, n in zip(ps, nominal, strict=True)
        ]
    )
    return {
        "criterion": (
            f"a wheel load at 0 (predicted: <= {margin:.0%} of nominal) or "
            f"vertical_lift > {tolerance * 1e3:g} mm, at any time in the run"
        ),
        "runs": int(actual.size),
        "runs_with_liftoff": int(actual.sum()),
        "detected": int((actual & predicted).sum()),
        "missed": int((actual & ~predicted).sum()),
        "false_alarms": int((~actual & predicted).sum()),
        "missed_runs": [int(r) for r in runs[actual & ~predicted]],
    }
