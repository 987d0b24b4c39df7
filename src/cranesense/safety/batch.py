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
_DANGER, _WARNING = Verdict.DANGER.severity, Verdict.WARNING.severity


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
    if quiet.all():
        return [(Verdict.SAFE, (), []) for _ in range(len(quiet))]
    # Python lists, not numpy scalars, inside the per-crane loop: indexing an array costs
    # about ten times a list's, at every crane's model step
    quiet_l, invalid_l, danger_l, warning_l = (
        a.tolist() for a in (quiet, invalid, danger, warning)
    )
    lifted_l, alarm_l, warn_l, change_l = (a.tolist() for a in (lifted, alarm, warn, change))
    lat_l, lift_l = lat.tolist(), lift.tolist()
    lat_fired_l, lift_fired_l = lat_fired.tolist(), lift_fired.tolist()
    for i, ok in enumerate(quiet_l):
        if ok:  # most rows of a batch fire nothing: no messages to write
            out.append((Verdict.SAFE, (), []))
            continue
        criteria: list[str] = []
        messages: list[str] = []
        severity = 0
        if invalid_l[i]:
            severity = Verdict.UNKNOWN.severity
            criteria.append("invalid_data")
            messages.append("invalid (non-finite) indicator or nominal load")
        # the gravest first: lift-off, then alarms, then warnings
        row_lifted, row_alarm, row_warn, row_change = (
            lifted_l[i],
            alarm_l[i],
            warn_l[i],
            change_l[i],
        )
        for j, w in enumerate(WHEELS):
            if row_lifted[j]:
                criteria.append("lift_off")
                messages.append(f"{w} wheel lifted off the rail (load 0 N)")
        for j, w in enumerate(WHEELS):
            if row_alarm[j]:
                criteria.append("wheel_load_alarm")
                messages.append(f"{w} wheel load {row_change[j]:+.1%} vs nominal (alarm)")
        for j, w in enumerate(WHEELS):
            if row_warn[j]:
                criteria.append("wheel_load_warning")
                messages.append(f"{w} wheel load {row_change[j]:+.1%} vs nominal (warning)")
        if lat_fired_l[i]:
            criteria.append("lateral_offset")
            messages.append(f"lateral offset {lat_l[i] * 1e3:+.1f} mm beyond the limit")
        if lift_fired_l[i]:
            criteria.append("vertical_lift")
            messages.append(f"vertical lift {lift_l[i] * 1e3:.2f} mm beyond the tolerance")
        if danger_l[i]:
            severity = max(severity, _DANGER)
        elif warning_l[i]:
            severity = max(severity, _WARNING)
        out.append((_BY_SEVERITY[severity], tuple(dict.fromkeys(criteria)), messages))
    return out
