"""The portal criteria over a whole run: corner loads, corner lift-off, the stability margin.

Thresholds from the crane spec's ``safety`` group:

* ``corner_load_warning`` / ``corner_load_alarm``: the change ``|N - N0| / N0`` of a corner's
  load against its static load ``N0`` for the trolley's position at that sample and the
  hoisted load (:func:`cranesense.safety.stability.static_corner_loads`: a trolley traversing
  the span moves load between the rails and is no hazard): WARNING, DANGER (the alarm
  replaces the warning for that corner);
* ``corner_lift_off``: a corner carrying nothing (its bogie has left the rail): DANGER;
* ``stability_margin``: stabilising over overturning moment about the current tipping line
  (the ``stability_margin`` channel) below ``stability_margin_warning`` (1/0.9): WARNING; at
  or below ``stability_margin_alarm`` (1.0): DANGER.

A run without the portal's channels (an older run file, a crane without a portal) or with them
all NaN skips these criteria. SI units: s, m, kg, N.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cranesense.safety.stability import static_corner_load_array
from cranesense.safety.verdict import Reason, Verdict
from cranesense.spec import CORNERS, CraneSpec

PORTAL_CRITERIA: tuple[str, ...] = (
    "corner_lift_off",
    "corner_load_alarm",
    "stability_margin",
    "corner_load_warning",
)
"""The criteria this module adds, in their order of equal severity."""

LOAD_CHANNELS: tuple[str, ...] = tuple(f"gantry_load_{c}" for c in CORNERS)


def portal_reasons(
    columns: Mapping[str, Any], crane: CraneSpec, hoisted_mass: float
) -> tuple[list[Reason], dict[str, Any]]:
    """The portal criteria over a run's columns, and a summary.

    Columns used: ``time``, ``trolley_x``, ``gantry_load_A1`` .. ``gantry_load_B2`` and, where
    present, ``stability_margin``. ``hoisted_mass`` is everything on the rope [kg].
    """
    if not crane.gantry.has_portal or any(n not in columns for n in (*LOAD_CHANNELS, "time")):
        return [], {}
    t = np.asarray(columns["time"], dtype=float)
    loads = np.column_stack([np.asarray(columns[n], dtype=float) for n in LOAD_CHANNELS])
    if not np.isfinite(loads).any():
        return [], {}
    x = np.asarray(columns.get("trolley_x", np.zeros(t.size)), dtype=float)
    nominal = static_corner_load_array(crane, x, hoisted_mass)
    with np.errstate(all="ignore"):
        change = (loads - nominal) / nominal
    lim = crane.safety
    reasons: list[Reason] = []
    size = np.where(np.isfinite(change), np.abs(change), -np.inf)
    for j, corner in enumerate(CORNERS):
        col = loads[:, j]
        lifted = np.isfinite(col) & (col <= 0.0)
        if lifted.any():
            i = int(np.argmax(lifted))  # when it first lifted
            reasons.append(
                Reason(
                    "corner_lift_off", corner, Verdict.DANGER, float(col[i]) + 0.0, 0.0,
                    f"gantry corner {corner} lifted off its rail at t = {t[i]:.2f} s",
                    float(t[i]),
                )
            )  # fmt: skip
        for criterion, verdict, limit, word in (
            ("corner_load_alarm", Verdict.DANGER, lim.corner_load_alarm, "alarm"),
            ("corner_load_warning", Verdict.WARNING, lim.corner_load_warning, "warning"),
        ):
            fired = size[:, j] >= limit
            if not fired.any():
                continue
            i = int(np.argmax(size[:, j]))
            reasons.append(
                Reason(
                    criterion, corner, verdict, float(size[i, j]), limit,
                    f"gantry corner {corner} load {change[i, j] * 100:+.1f}% vs its static "
                    f"{nominal[i, j]:,.0f} N ({word} at {limit * 100:g}%) at t = {t[i]:.2f} s",
                    float(t[i]),
                )
            )  # fmt: skip
            break  # an alarm replaces the warning for this corner
    summary: dict[str, Any] = {
        "corner_load_min": dict(zip(CORNERS, np.nanmin(loads, axis=0).tolist(), strict=True)),
        "corner_load_change_max": dict(zip(CORNERS, np.max(size, axis=0).tolist(), strict=True)),
    }
    if "stability_margin" in columns:
        margin = np.asarray(columns["stability_margin"], dtype=float)
        finite = np.isfinite(margin)
        if finite.any():
            low = float(np.min(margin[finite]))
            summary["stability_margin_min"] = low
            for verdict, below in (
                (Verdict.DANGER, finite & (margin <= lim.stability_margin_alarm)),
                (Verdict.WARNING, finite & (margin < lim.stability_margin_warning)),
            ):
                if not below.any():
                    continue
                i = int(np.argmax(below))  # the warning comes before the corners lift
                limit = (
                    lim.stability_margin_alarm
                    if verdict is Verdict.DANGER
                    else lim.stability_margin_warning
                )
                reasons.append(
                    Reason(
                        "stability_margin", None, verdict, low, limit,
                        f"portal stability margin {margin[i]:.3f} (limit {limit:.3g}; lowest "
                        f"{low:.3f}) at t = {t[i]:.2f} s",
                        float(t[i]),
                    )
                )  # fmt: skip
                break
    reasons.sort(key=lambda r: (-r.verdict.severity, PORTAL_CRITERIA.index(r.criterion)))
    return reasons, summary
