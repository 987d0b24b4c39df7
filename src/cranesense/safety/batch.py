"""The Table 3 criteria for many cranes at once, for the real-time service.

Same rules as :func:`cranesense.safety.assess_sample` (tests hold the two together), vectorised
over cranes, each with its own nominal loads, and without building the full assessment: a
verdict, the criteria that fired and one short message per criterion. SI units: N, m.
"""

from __future__ import annotations

import numpy as np

from cranesense.safety.verdict import Verdict
from cranesense.spec import WHEELS, SafetyLimits

_BY_SEVERITY = {v.severity: v for v in Verdict}


def assess_batch(
    wheel_loads: np.ndarray,
    lateral_offset: np.ndarray,
    vertical_lift: np.ndarray,
    nominal_wheel_load: np.ndarray,
    limits: SafetyLimits,
) -> list[tuple[Verdict, tuple[str, ...], list[str]]]:
    """Verdict, criteria and messages per crane.

    Parameters
    ----------
    wheel_loads, nominal_wheel_load
        Shape ``(n, 4)`` in ``WHEELS`` order [N].
    lateral_offset, vertical_lift
        Shape ``(n,)`` [m].
    limits
        The crane's safety limits.
    """
    loads = np.asarray(wheel_loads, dtype=float)
    n0 = np.asarray(nominal_wheel_load, dtype=float)
    lat = np.asarray(lateral_offset, dtype=float)
    lift = np.asarray(vertical_lift, dtype=float)
    with np.errstate(all="ignore"):
        change = (loads - n0) / n0
    size = np.abs(change)
    nominal_ok = np.isfinite(n0) & (n0 > 0)
    finite = np.isfinite(loads)
    rated = finite & nominal_ok
    alarm = rated & (size >= limits.wheel_load_alarm)
    warn = rated & (size >= limits.wheel_load_warning) & ~alarm
    lifted = finite & (loads <= 0)
    lat_fired = np.isfinite(lat) & (np.abs(lat) > limits.lateral_offset_limit)
    lift_fired = np.isfinite(lift) & (lift > limits.vertical_lift_tolerance)
    invalid = (~finite | ~nominal_ok).any(axis=1) | ~np.isfinite(lat) | ~np.isfinite(lift)

    danger = lifted.any(axis=1) | alarm.any(axis=1) | lat_fired | lift_fired
    warning = warn.any(axis=1)
    quiet = ~(invalid | danger | warning)
    out: list[tuple[Verdict, tuple[str, ...], list[str]]] = []
    for i, ok in enumerate(quiet.tolist()):
        if ok:  # most rows of a batch fire nothing: no messages to write
            out.append((Verdict.SAFE, (), []))
            continue
        criteria: list[str] = []
        messages: list[str] = []
        severity = 0
        if invalid[i]:
            severity = Verdict.UNKNOWN.severity
            criteria.append("invalid_data")
            messages.append("invalid (non-finite) indicator or nominal load")
        # the gravest first: lift-off, then alarms, then warnings
        for j, w in enumerate(WHEELS):
            if lifted[i, j]:
                criteria.append("lift_off")
                messages.append(f"{w} wheel lifted off the rail (load 0 N)")
        for j, w in enumerate(WHEELS):
            if alarm[i, j]:
                criteria.append("wheel_load_alarm")
                messages.append(f"{w} wheel load {change[i, j]:+.1%} vs nominal (alarm)")
        for j, w in enumerate(WHEELS):
            if warn[i, j]:
                criteria.append("wheel_load_warning")
                messages.append(f"{w} wheel load {change[i, j]:+.1%} vs nominal (warning)")
        if lat_fired[i]:
            criteria.append("lateral_offset")
            messages.append(f"lateral offset {lat[i] * 1e3:+.1f} mm beyond the limit")
        if lift_fired[i]:
            criteria.append("vertical_lift")
            messages.append(f"vertical lift {lift[i] * 1e3:.2f} mm beyond the tolerance")
        if danger[i]:
            severity = max(severity, Verdict.DANGER.severity)
        elif warning[i]:
            severity = max(severity, Verdict.WARNING.severity)
        out.append((_BY_SEVERITY[severity], tuple(dict.fromkeys(criteria)), messages))
    return out
