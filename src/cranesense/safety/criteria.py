"""The safety criteria of Wang et al. (2025), Table 3, for one sample or a whole run.

Thresholds come only from :class:`cranesense.spec.SafetyLimits`:

* wheel-load change ``c = |N - N0| / N0`` per wheel: ``c >= wheel_load_warning`` warns,
  ``c >= wheel_load_alarm`` is DANGER (the alarm replaces the warning for that wheel);
* ``N <= 0``: the wheel lifted off the rail, DANGER (besides the alarm);
* ``|lateral offset| > lateral_offset_limit``: DANGER;
* ``vertical lift > vertical_lift_tolerance``: DANGER;
* a NaN/Inf input or a non-positive nominal load: UNKNOWN (never SAFE).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cranesense.safety import _inputs
from cranesense.safety._indicators import indicators, worst_index
from cranesense.safety._reasons import ReasonBuilder
from cranesense.safety.verdict import Assessment, worst
from cranesense.spec import WHEELS, SafetyLimits


def assess_sample(
    wheel_loads: Mapping[str, float],
    lateral_offset: float,
    vertical_lift: float,
    nominal_wheel_load: Mapping[str, float],
    limits: SafetyLimits,
) -> Assessment:
    """Apply the criteria to one state.

    Parameters
    ----------
    wheel_loads : Mapping[str, float]
        Vertical load per wheel (``WHEELS``) [N].
    lateral_offset : float
        Lateral trolley offset [m].
    vertical_lift : float
        Vertical lift of the centre of mass [m].
    nominal_wheel_load : Mapping[str, float]
        Static load per wheel [N].
    limits : SafetyLimits
        The crane's safety limits.

    Returns
    -------
    Assessment
        With ``time`` None; the run maxima equal the current values.
    """
    _inputs.wheel_keys(wheel_loads, "wheel_loads")
    loads = np.array([[_inputs.scalar(wheel_loads[w], f"wheel_loads[{w}]") for w in WHEELS]])
    lat = np.array([_inputs.scalar(lateral_offset, "lateral_offset")])
    vert = np.array([_inputs.scalar(vertical_lift, "vertical_lift")])
    return _assess(None, loads, lat, vert, _inputs.nominal(nominal_wheel_load), limits)


def assess_run(
    time: np.ndarray,
    wheel_loads: Mapping[str, np.ndarray],
    lateral_offset: np.ndarray,
    vertical_lift: np.ndarray,
    nominal_wheel_load: Mapping[str, float],
    limits: SafetyLimits,
) -> Assessment:
    """Apply the criteria to every sample of a run and report its worst moment.

    Parameters
    ----------
    time : np.ndarray
        Sample times [s], shape (n,).
    wheel_loads : Mapping[str, np.ndarray]
        Load per wheel [N], each shape (n,).
    lateral_offset, vertical_lift : np.ndarray
        Lateral offset and vertical lift [m], shape (n,).
    nominal_wheel_load : Mapping[str, float]
        Static load per wheel [N].
    limits : SafetyLimits
        The crane's safety limits.

    Returns
    -------
    Assessment
        State at the worst moment (highest severity, then lowest ``min N/N0``, then largest
        ``|lateral offset|``, then earliest); reasons are every criterion that fired at any
        time, one per (criterion, wheel), with its most severe value.

    Raises
    ------
    ValueError
        On a missing wheel, a non-1-D channel or channels of different lengths.
    """
    _inputs.wheel_keys(wheel_loads, "wheel_loads")
    names = ["time", *(f"wheel_loads[{w}]" for w in WHEELS), "lateral_offset", "vertical_lift"]
    values = [time, *(wheel_loads[w] for w in WHEELS), lateral_offset, vertical_lift]
    return _assess_series(names, values, nominal_wheel_load, limits)


def assess_frame(
    columns: Mapping[str, Any],
    nominal_wheel_load: Mapping[str, float],
    limits: SafetyLimits,
) -> Assessment:
    """:func:`assess_run` on a run's columns.

    Parameters
    ----------
    columns : Mapping[str, array-like]
        Columns ``time``, ``wheel_load_FL`` .. ``wheel_load_RR``, ``lateral_offset`` and
        ``vertical_lift`` (others are ignored), e.g. a run's Parquet table.
    nominal_wheel_load : Mapping[str, float]
        Static load per wheel [N].
    limits : SafetyLimits
        The crane's safety limits.

    Returns
    -------
    Assessment
        As :func:`assess_run`.
    """
    names = ["time", *(f"wheel_load_{w}" for w in WHEELS), "lateral_offset", "vertical_lift"]
    values, missing = [], []
    for name in names:
        try:
            values.append(columns[name])
        except KeyError:
            missing.append(name)
    if missing:
        raise ValueError(f"columns are missing {missing}; a run needs columns {names}")
    return _assess_series(names, values, nominal_wheel_load, limits)


def _assess_series(
    names: Sequence[str],
    values: Sequence[Any],
    nominal_wheel_load: Mapping[str, float],
    limits: SafetyLimits,
) -> Assessment:
    t = _inputs.series(values[0], names[0], None)
    if t.shape[0] == 0:
        raise ValueError("time has no samples; a run needs at least one")
    n = t.shape[0]
    arrays = [_inputs.series(v, name, n) for name, v in zip(names[1:], values[1:], strict=True)]
    loads = np.column_stack(arrays[: len(WHEELS)])
    lat, vert = arrays[len(WHEELS)], arrays[len(WHEELS) + 1]
    return _assess(t, loads, lat, vert, _inputs.nominal(nominal_wheel_load), limits)


def _assess(
    t: np.ndarray | None,
    loads: np.ndarray,
    lat: np.ndarray,
    vert: np.ndarray,
    n0: np.ndarray,
    limits: SafetyLimits,
) -> Assessment:
    f = indicators(t, loads, lat, vert, n0, limits)
    i = worst_index(f, loads, n0, lat)
    reasons = ReasonBuilder(t, loads, lat, vert, n0, limits, f, i).build()
    verdict = worst(r.verdict for r in reasons)
    assert verdict.severity == f.severity[i], "worst moment disagrees with the reasons"

    finite = ~f.bad_load
    return Assessment(
        verdict=verdict,
        reasons=reasons,
        nominal_wheel_load=_per_wheel(n0),
        wheel_loads=_per_wheel(loads[i]),
        wheel_load_change=_per_wheel(f.change[i]),
        lateral_offset=float(lat[i]),
        vertical_lift=float(vert[i]),
        time=None if t is None else float(t[i]),
        wheel_load_min=_per_wheel(_masked(loads, finite, np.min)),
        wheel_load_change_max=_per_wheel(_masked(f.size, finite & f.nominal_ok, np.max)),
        lateral_offset_max=float(_masked(np.abs(lat), ~f.bad_lat, np.max)),
        vertical_lift_max=float(_masked(vert, ~f.bad_vert, np.max)),
    )


def _masked(x: np.ndarray, mask: np.ndarray, reduce: Any) -> np.ndarray:
    """`reduce` (np.min or np.max) over axis 0 of `x` where `mask`; NaN where nothing is."""
    fill = np.inf if reduce is np.min else -np.inf
    out = reduce(np.where(mask, x, fill), axis=0)
    return np.where(mask.any(axis=0), out, np.nan)


def _per_wheel(x: np.ndarray) -> dict[str, float]:
    return {w: float(v) for w, v in zip(WHEELS, x, strict=True)}
