"""Per-sample indicators of the criteria, vectorised over a run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cranesense.safety.verdict import Verdict
from cranesense.spec import SafetyLimits


@dataclass
class Flags:
    """Per-sample indicators, arrays of shape (n,) or (n, 4)."""

    change: np.ndarray  # signed (N - N0) / N0, NaN where N0 is invalid
    size: np.ndarray  # |change|
    nominal_ok: np.ndarray  # (4,)
    bad_load: np.ndarray
    bad_lat: np.ndarray
    bad_vert: np.ndarray
    bad_time: np.ndarray
    warn: np.ndarray
    alarm: np.ndarray
    lift: np.ndarray
    lat: np.ndarray
    vert: np.ndarray
    severity: np.ndarray


def indicators(
    t: np.ndarray | None,
    loads: np.ndarray,
    lat: np.ndarray,
    vert: np.ndarray,
    n0: np.ndarray,
    limits: SafetyLimits,
) -> Flags:
    """Which criterion fires for which sample (and wheel), and each sample's severity."""
    nominal_ok = np.isfinite(n0) & (n0 > 0)
    with np.errstate(all="ignore"):
        change = (loads - n0) / n0
    change[:, ~nominal_ok] = np.nan
    size = np.abs(change)
    finite = np.isfinite(loads)
    rated = finite & nominal_ok
    alarm = rated & (size >= limits.wheel_load_alarm)
    warn = rated & (size >= limits.wheel_load_warning) & ~alarm
    lift = finite & (loads <= 0)
    lat_fired = np.isfinite(lat) & (np.abs(lat) > limits.lateral_offset_limit)
    vert_fired = np.isfinite(vert) & (vert > limits.vertical_lift_tolerance)
    bad_time = np.zeros(len(lat), bool) if t is None else ~np.isfinite(t)
    bad_lat, bad_vert = ~np.isfinite(lat), ~np.isfinite(vert)
    invalid = (~finite).any(axis=1) | bad_lat | bad_vert | bad_time | (~nominal_ok).any()

    severity = np.zeros(len(lat), np.int8)
    severity[warn.any(axis=1)] = Verdict.WARNING.severity
    danger = alarm.any(axis=1) | lift.any(axis=1) | lat_fired | vert_fired
    severity[danger] = Verdict.DANGER.severity
    severity[invalid] = Verdict.UNKNOWN.severity
    return Flags(
        change,
        size,
        nominal_ok,
        ~finite,
        bad_lat,
        bad_vert,
        bad_time,
        warn,
        alarm,
        lift,
        lat_fired,
        vert_fired,
        severity,
    )


def worst_index(f: Flags, loads: np.ndarray, n0: np.ndarray, lat: np.ndarray) -> int:
    """The worst sample: highest severity, lowest min N/N0, largest |lateral|, earliest."""
    with np.errstate(all="ignore"):
        ratio = loads / n0
    ratio = np.where(np.isfinite(ratio) & f.nominal_ok, ratio, np.inf).min(axis=1)
    abs_lat = np.where(np.isfinite(lat), np.abs(lat), -np.inf)
    # lexsort: last key is primary; stable, so equal keys keep the earliest sample.
    return int(np.lexsort((-abs_lat, ratio, -f.severity.astype(np.int64)))[0])
