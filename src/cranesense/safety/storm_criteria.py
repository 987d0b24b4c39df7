"""The storm criteria over a whole run: runaway, brake margin, buffer impacts, the wind limit.

Thresholds come from the crane spec (``safety``, the carriages' rated speeds and buffers, the
advisory wind limits):

* ``runaway``: a carriage moving faster than ``moving_speed`` while its brake is applied, or
  more than ``runaway_overspeed`` above its rated speed: DANGER;
* ``brake_margin``: what holds a carriage (:mod:`cranesense.safety.storm`) over the wind
  force along its rails: below ``brake_margin_warning`` WARNING, below ``brake_margin_alarm``
  DANGER; unbounded without wind;
* ``buffer_impact``: a carriage meeting its end buffer faster than the buffer's rated speed,
  or using up its stroke (or meeting an end stop without a buffer): DANGER;
* ``wind_limit``: working (a drive torque, hoisting, or a released brake) while the gust (the
  ``gust_window`` running mean of the wind at the crane) exceeds the load-dependent pre-alarm
  (WARNING) or alarm (DANGER) speed.

:func:`assess_operation` joins them and the portal criteria
(:mod:`cranesense.safety.portal_criteria`) to the Table 3 verdict of
:func:`cranesense.safety.assess_frame`. SI units: s, m, m/s, N, kg, rad.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cranesense.safety import storm
from cranesense.safety.criteria import assess_frame
from cranesense.safety.portal_criteria import portal_reasons
from cranesense.safety.verdict import Assessment, Reason, Verdict, worst
from cranesense.spec import WHEELS, CraneSpec, Scenario

_AXIS = {"trolley": ("trolley_speed", "trolley_x"), "gantry": ("gantry_speed", "gantry_y")}


@dataclass(frozen=True)
class Operation:
    """What the crane was set to do, beyond its channels: brakes, clamps, pin, rail, wind.

    Attributes
    ----------
    trolley_brake, gantry_brake, rail_clamps, storm_pin
        Which holds are applied.
    wind_direction
        Direction the wind blows towards, from ``x`` [rad].
    hoisted_mass
        Everything on the rope [kg].
    adhesion_factor
        The rail's state (1 dry).
    gate_area
        The hoisted gate's areas along x and y [m^2], None for the crane's gate.
    """

    trolley_brake: bool
    gantry_brake: bool
    rail_clamps: bool
    storm_pin: bool
    wind_direction: float
    hoisted_mass: float
    adhesion_factor: float = 1.0
    gate_area: tuple[float, float] | None = None

    @classmethod
    def of(cls, scenario: Scenario, crane: CraneSpec) -> Operation:
        """The operation a scenario describes on ``crane``."""
        pl = scenario.payload
        area = None
        if pl.area_x is not None or pl.area_y is not None:
            area = (
                crane.gate.area_x if pl.area_x is None else pl.area_x,
                crane.gate.area_y if pl.area_y is None else pl.area_y,
            )
        if pl.mass <= 0.0:
            area = (0.0, 0.0)
        return cls(
            trolley_brake=scenario.trolley.brake,
            gantry_brake=scenario.gantry.brake,
            rail_clamps=scenario.gantry.rail_clamps,
            storm_pin=scenario.gantry.storm_pin,
            wind_direction=scenario.wind.direction,
            hoisted_mass=pl.mass + crane.hoist.lifting_beam_mass,
            adhesion_factor=scenario.track.adhesion_factor,
            gate_area=area,
        )


def running_mean(t: np.ndarray, v: np.ndarray, window: float) -> np.ndarray:
    """Mean of ``v`` over the trailing ``window`` seconds at each sample."""
    csum = np.concatenate([[0.0], np.cumsum(v)])
    start = np.searchsorted(t, t - window, side="left")
    idx = np.arange(v.size)
    return (csum[idx + 1] - csum[start]) / (idx + 1 - start)


def impacts(
    t: np.ndarray, speed: np.ndarray, stroke: np.ndarray
) -> list[tuple[float, float, int, int]]:
    """Each buffer contact: (time, impact speed, first, last sample index)."""
    touching = stroke > 0.0
    out = []
    k = 0
    n = touching.size
    while k < n:
        if not touching[k]:
            k += 1
            continue
        first = k
        while k < n and touching[k]:
            k += 1
        before = max(first - 1, 0)
        out.append((float(t[first]), float(abs(speed[before])), first, k - 1))
    return out


@dataclass
class _Run:
    t: np.ndarray
    cols: Mapping[str, Any]
    crane: CraneSpec
    op: Operation

    def col(self, name: str) -> np.ndarray | None:
        if name not in self.cols:
            return None
        return np.asarray(self.cols[name], dtype=float)

    def when(self, i: int) -> str:
        return f" at t = {self.t[i]:.2f} s"

    def reason(
        self, criterion: str, verdict: Verdict, value: float, limit: float, i: int, msg: str
    ) -> Reason:
        return Reason(criterion, None, verdict, value, limit, msg + self.when(i), float(self.t[i]))


def storm_reasons(
    columns: Mapping[str, Any], crane: CraneSpec, operation: Operation
) -> tuple[list[Reason], dict[str, Any]]:
    """The storm criteria over a run's columns, and a summary per carriage.

    Columns used where present: ``time``, ``trolley_speed``, ``gantry_speed``, ``trolley_x``,
    ``gantry_y``, ``wind_speed``, the wheel loads, ``buffer_stroke_*``, ``buffer_force_*``,
    ``trolley_torque``, ``gantry_torque``, ``hoist_speed``. A criterion whose channels are
    missing is skipped.
    """
    t = np.asarray(columns["time"], dtype=float)
    run = _Run(t, columns, crane, operation)
    reasons: list[Reason] = []
    summary: dict[str, Any] = {}
    for carriage in storm.CARRIAGES:
        part = _carriage(run, carriage, reasons)
        if part:
            summary[carriage] = part
    wind = _wind_limit(run, reasons)
    if wind:
        summary["wind"] = wind
    return reasons, summary


def _carriage(run: _Run, carriage: str, reasons: list[Reason]) -> dict[str, Any]:
    crane, op, lim = run.crane, run.op, run.crane.safety
    spec = crane.trolley if carriage == "trolley" else crane.gantry
    braked = op.trolley_brake if carriage == "trolley" else op.gantry_brake
    speed_name, pos_name = _AXIS[carriage]
    v = run.col(speed_name)
    out: dict[str, Any] = {}
    if v is not None and v.size:
        av = np.abs(v)
        i = int(np.argmax(av))
        over = spec.max_speed * (1.0 + lim.runaway_overspeed)
        out["speed_max"] = float(av[i])
        out["rated_speed"] = spec.max_speed
        if braked and av[i] > lim.moving_speed:
            reasons.append(
                run.reason(
                    "runaway", Verdict.DANGER, float(av[i]), lim.moving_speed, i,
                    f"{carriage} moving at {av[i]:.2f} m/s with its brake applied",
                )
            )  # fmt: skip
        elif av[i] > over:
            reasons.append(
                run.reason(
                    "runaway", Verdict.DANGER, float(av[i]), over, i,
                    f"{carriage} at {av[i]:.2f} m/s, {av[i] / spec.max_speed:.1f} x its rated "
                    f"{spec.max_speed:g} m/s",
                )
            )  # fmt: skip
    margin = _brake_margin(run, carriage, braked)
    if margin is not None:
        m = float(margin.min())
        out["brake_margin_min"] = None if math.isinf(m) else m
        for verdict, limit in (
            (Verdict.DANGER, lim.brake_margin_alarm),
            (Verdict.WARNING, lim.brake_margin_warning),
        ):
            below = margin < limit
            if not below.any():
                continue
            # when it first fell below: the warning comes before anything moves
            i = int(np.argmax(below))
            what = "its brakes" if braked else "its drive"
            reasons.append(
                run.reason(
                    "brake_margin", verdict, m, limit, i,
                    f"{carriage}: {what} can hold {margin[i]:.3f} x the wind along its rails "
                    f"(limit {limit:g}; lowest {m:.2f})",
                )
            )  # fmt: skip
            break
    stroke = run.col(f"buffer_stroke_{carriage}")
    force = run.col(f"buffer_force_{carriage}")
    if stroke is not None and v is not None:
        out["buffer_force_max"] = float(np.max(force)) if force is not None else None
        out["buffer_stroke_max"] = float(np.max(stroke)) if stroke.size else 0.0
        out["impacts"] = []
        buf = spec.buffer
        for when, speed, first, last in impacts(run.t, v, stroke):
            used = float(np.max(stroke[first : last + 1]))
            out["impacts"].append({"time": when, "speed": speed, "stroke": used})
            rated = buf.rated_speed if buf is not None else 0.0
            solid = buf is None or used > buf.stroke
            if speed > rated or solid:
                what = (
                    "its end stop (no buffer)"
                    if buf is None
                    else f"its end buffer at {speed:.2f} m/s (rated {rated:g} m/s)"
                )
                if buf is not None and solid:
                    what += f", stroke used up ({used * 1e3:.0f} of {buf.stroke * 1e3:.0f} mm)"
                reasons.append(
                    run.reason(
                        "buffer_impact", Verdict.DANGER, speed, rated, first,
                        f"{carriage} hit {what}",
                    )
                )  # fmt: skip
        if spec.travel_range is not None:
            out["travel_range"] = list(spec.travel_range)
        pos = run.col(pos_name)
        if pos is not None:
            out["position_min"], out["position_max"] = float(pos.min()), float(pos.max())
    return out


def _brake_margin(run: _Run, carriage: str, braked: bool) -> np.ndarray | None:
    crane, op = run.crane, run.op
    wind = run.col("wind_speed")
    if wind is None:
        return None
    force = np.abs(
        [
            storm.wind_force_along(
                crane, carriage, float(w), op.wind_direction, op.hoisted_mass, op.gate_area
            )
            for w in wind
        ]
    )
    if carriage == "trolley":
        names = [f"wheel_load_{w}" for w in WHEELS]
        if any(n not in run.cols for n in names):
            return None
        loads = np.column_stack([run.col(n) for n in names])
        hold = np.array(
            [storm.trolley_hold(crane, row, braked, op.adhesion_factor) for row in loads]
        )
    else:
        hold = np.full(
            wind.size,
            storm.gantry_hold(
                crane, op.hoisted_mass, braked, op.rail_clamps, op.storm_pin, op.adhesion_factor
            ),
        )
        pin = run.col("storm_pin")
        if op.storm_pin and pin is not None:
            hold = hold - (1.0 - np.clip(pin, 0.0, 1.0)) * crane.gantry.storm_pin_force
    with np.errstate(divide="ignore"):
        return np.where(force > 0.0, hold / np.where(force > 0.0, force, 1.0), np.inf)


def _wind_limit(run: _Run, reasons: list[Reason]) -> dict[str, Any]:
    crane, op, lim = run.crane, run.op, run.crane.safety
    wind = run.col("wind_speed")
    if wind is None or not wind.size:
        return {}
    gust = running_mean(run.t, np.abs(wind), lim.gust_window)
    working = np.zeros(wind.size, dtype=bool)
    for name in ("trolley_torque", "gantry_torque", "hoist_speed"):
        x = run.col(name)
        if x is not None:
            working |= np.abs(x) > 0.0
    if not (op.trolley_brake and op.gantry_brake):
        working[:] = True  # a released brake is working the crane
    pre, alarm = storm.wind_limits(crane, op.hoisted_mass)
    out = {"gust_max": float(gust.max()), "pre_alarm": pre, "alarm": alarm}
    for verdict, limit, stage in (
        (Verdict.DANGER, alarm, "alarm"),
        (Verdict.WARNING, pre, "pre-alarm"),
    ):
        beyond = working & (gust > limit)
        if beyond.any():
            i = int(np.argmax(np.where(beyond, gust, -np.inf)))
            reasons.append(
                run.reason(
                    "wind_limit", verdict, float(gust[i]), limit, i,
                    f"working in a {gust[i]:.1f} m/s gust, above the in-service {stage} of "
                    f"{limit:.1f} m/s for {op.hoisted_mass / 1e3:.1f} t hoisted",
                )
            )  # fmt: skip
            break
    return out


def assess_operation(
    columns: Mapping[str, Any],
    nominal_wheel_load: Mapping[str, float],
    crane: CraneSpec,
    operation: Operation,
) -> Assessment:
    """The Table 3 verdict of :func:`assess_frame` joined with the storm and portal criteria.

    The verdict is the worst of every reason; the state fields stay those of the Table 3
    criteria's worst moment; ``storm`` holds the carriages' and the wind's summary, and under
    ``portal`` the corners' and the stability margin's
    (:func:`cranesense.safety.portal_criteria.portal_reasons`).
    """
    table3 = assess_frame(columns, nominal_wheel_load, crane.safety)
    extra, summary = storm_reasons(columns, crane, operation)
    portal, portal_summary = portal_reasons(columns, crane, operation.hoisted_mass)
    extra = [*extra, *portal]
    if portal_summary:
        summary["portal"] = portal_summary
    # stable: Table 3's own order stays within a severity, the storm's reasons follow it
    reasons = sorted((*table3.reasons, *extra), key=lambda r: -r.verdict.severity)
    return dataclasses.replace(
        table3,
        verdict=worst(r.verdict for r in reasons),
        reasons=tuple(reasons),
        storm=summary,
    )
