"""The portal criteria on one sample of measured corner loads, for the real-time service.

Where a crane has load cells at its bogies (or leg load pins) it sends the four corner loads
(the sample channels ``gantry_load_A1`` .. ``gantry_load_B2`` [N], named as the model's
outputs); with the trolley's position and the hoisted mass they give the same criteria as
:mod:`cranesense.safety.portal_criteria` over a run:
``corner_load_warning`` / ``corner_load_alarm`` against the static corner load for that trolley
position and load, ``corner_lift_off`` (a corner carrying at most ``corner_lift_tolerance`` of
its static load: the cells' accuracy, ``wheel_load_tolerance``), and ``stability_margin`` from
the measured loads (the model's definition: the weights' moment about each tipping line over
that moment less the corner loads' moment about it). A NaN corner skips the criteria that need
it. SI units: m, kg, N.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

from cranesense.safety import stability as st
from cranesense.safety import storm
from cranesense.safety.verdict import Verdict, worst
from cranesense.spec import CORNERS, CraneSpec

MARGIN_CAP = 100.0
"""Largest stability margin reported (nothing overturning), as the model's channel."""


class PortalJudgement(NamedTuple):
    """One sample's portal judgement."""

    verdict: Verdict
    criteria: tuple[str, ...]
    messages: list[str]
    stability_margin: float
    corner_load_change: dict[str, float]


def measured_stability_margin(
    crane: CraneSpec, loads: Mapping[str, float], trolley_x: float, hoisted_mass: float
) -> float:
    """Stability margin about the current tipping line from measured corner loads [-]."""
    ga = crane.gantry
    total = storm.gantry_weight(crane, hoisted_mass)
    mx, my = st.trolley_moments(crane, trolley_x, hoisted_mass)
    a, b = ga.span / 2.0, ga.base / 2.0
    n = {c: float(loads[c]) for c in CORNERS}
    best = MARGIN_CAP
    for stab, resist in (
        (total * a - mx, 2 * a * (n["A1"] + n["A2"])),  # about rail B
        (total * a + mx, 2 * a * (n["B1"] + n["B2"])),  # about rail A
        (total * b - my, 2 * b * (n["A1"] + n["B1"])),  # about end 2
        (total * b + my, 2 * b * (n["A2"] + n["B2"])),  # about end 1
    ):
        over = stab - resist
        if math.isfinite(over) and over * MARGIN_CAP > stab:
            best = min(best, stab / over)
    return best


def judge_corners(
    crane: CraneSpec, loads: Mapping[str, float], trolley_x: float, hoisted_mass: float
) -> PortalJudgement:
    """The portal criteria on one sample of measured corner loads (by corner name) [N]."""
    lim = crane.safety
    nominal = st.static_corner_loads(crane, trolley_x, hoisted_mass)
    fired: list[tuple[str, Verdict, str]] = []
    change: dict[str, float] = {}
    for c in CORNERS:
        n = float(loads.get(c, math.nan))
        if not math.isfinite(n):
            continue
        ch = (n - nominal[c]) / nominal[c]
        change[c] = ch
        if n <= lim.wheel_load_tolerance * nominal[c]:
            fired.append(("corner_lift_off", Verdict.DANGER, f"gantry corner {c} lifted off"))
        if abs(ch) >= lim.corner_load_alarm:
            fired.append(("corner_load_alarm", Verdict.DANGER, f"corner {c} load {ch * 100:+.0f}%"))
        elif abs(ch) >= lim.corner_load_warning:
            fired.append(
                ("corner_load_warning", Verdict.WARNING, f"corner {c} load {ch * 100:+.0f}%")
            )
    margin = math.nan
    if len(change) == len(CORNERS):
        margin = measured_stability_margin(crane, loads, trolley_x, hoisted_mass)
        if margin <= lim.stability_margin_alarm:
            fired.append(("stability_margin", Verdict.DANGER, f"stability margin {margin:.2f}"))
        elif margin < lim.stability_margin_warning:
            fired.append(("stability_margin", Verdict.WARNING, f"stability margin {margin:.2f}"))
    criteria = tuple(dict.fromkeys(f[0] for f in fired))
    return PortalJudgement(
        worst(f[1] for f in fired), criteria, [f[2] for f in fired], margin, change
    )
