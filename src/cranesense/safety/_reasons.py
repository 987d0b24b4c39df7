"""Reasons: one per (criterion, wheel) that fired, at its most severe sample."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cranesense.safety._indicators import Flags
from cranesense.safety.verdict import Reason, Verdict
from cranesense.spec import WHEELS, SafetyLimits

_ORDER = (
    "invalid_data",
    "lift_off",
    "wheel_load_alarm",
    "lateral_offset",
    "vertical_lift",
    "wheel_load_warning",
)
"""Order of reasons of equal severity."""


def _pct(x: float) -> str:
    return f"{x * 100:g}%"


@dataclass
class ReasonBuilder:
    """Builds the reasons: one per (criterion, wheel) that fired, at its most severe sample."""

    t: np.ndarray | None
    loads: np.ndarray
    lat: np.ndarray
    vert: np.ndarray
    n0: np.ndarray
    limits: SafetyLimits
    f: Flags
    worst: int

    def build(self) -> tuple[Reason, ...]:
        out = self._invalid()
        for j, w in enumerate(WHEELS):
            out += self._wheel(j, w)
        f, lim = self.f, self.limits
        if f.lat.any():
            i = _pick(np.abs(self.lat), f.lat, np.argmax)
            x = float(self.lat[i])
            out.append(
                self._reason(
                    "lateral_offset",
                    None,
                    Verdict.DANGER,
                    abs(x),
                    lim.lateral_offset_limit,
                    i,
                    f"lateral offset {x * 1e3:+.1f} mm exceeds the limit of "
                    f"±{lim.lateral_offset_limit * 1e3:g} mm",
                )
            )
        if f.vert.any():
            i = _pick(self.vert, f.vert, np.argmax)
            v = float(self.vert[i])
            out.append(
                self._reason(
                    "vertical_lift",
                    None,
                    Verdict.DANGER,
                    v,
                    lim.vertical_lift_tolerance,
                    i,
                    f"vertical lift {v * 1e3:.2f} mm exceeds the tolerance of "
                    f"{lim.vertical_lift_tolerance * 1e3:g} mm",
                )
            )
        wheel_rank = {w: k for k, w in enumerate(WHEELS)}
        out.sort(
            key=lambda r: (
                -r.verdict.severity,
                _ORDER.index(r.criterion),
                -1 if r.wheel is None else wheel_rank[r.wheel],
            )
        )
        return tuple(out)

    def _wheel(self, j: int, w: str) -> list[Reason]:
        f, lim, n0 = self.f, self.limits, float(self.n0[j])
        out = []
        if f.lift[:, j].any():
            i = _pick(self.loads[:, j], f.lift[:, j], np.argmin)
            load = float(self.loads[i, j]) + 0.0  # no "-0 N"
            out.append(
                self._reason(
                    "lift_off",
                    w,
                    Verdict.DANGER,
                    load,
                    0.0,
                    i,
                    f"{w} wheel lifted off the rail (load {load:,.0f} N)",
                )
            )
        for criterion, fired, verdict, limit, word in (
            ("wheel_load_alarm", f.alarm, Verdict.DANGER, lim.wheel_load_alarm, "alarm"),
            ("wheel_load_warning", f.warn, Verdict.WARNING, lim.wheel_load_warning, "warning"),
        ):
            if not fired[:, j].any():
                continue
            i = _pick(f.size[:, j], fired[:, j], np.argmax)
            change = float(f.change[i, j])
            out.append(
                self._reason(
                    criterion,
                    w,
                    verdict,
                    abs(change),
                    limit,
                    i,
                    f"{w} wheel load {change * 100:+.1f}% vs nominal {n0:,.0f} N "
                    f"({word} at {_pct(limit)})",
                )
            )
            break  # an alarm at any time replaces the warning for this wheel
        return out

    def _invalid(self) -> list[Reason]:
        f, out = self.f, []
        for j, w in enumerate(WHEELS):
            parts, value, limit, at = [], np.nan, np.nan, None
            if not f.nominal_ok[j]:
                value, limit = float(self.n0[j]), 0.0
                parts.append(f"nominal load of {w} is {value:,.0f} N; it must be positive")
            if f.bad_load[:, j].any():
                i, text = self._bad(f.bad_load[:, j], f"wheel load {w}", self.loads[:, j])
                if not parts:
                    value, at = float(self.loads[i, j]), i
                parts.append(text)
            if parts:
                out.append(
                    self._reason(
                        "invalid_data",
                        w,
                        Verdict.UNKNOWN,
                        value,
                        limit,
                        at,
                        "; ".join(parts),
                    )
                )
        parts, value, at = [], np.nan, None
        channels = [
            ("lateral offset", f.bad_lat, self.lat),
            ("vertical lift", f.bad_vert, self.vert),
        ]
        if self.t is not None:
            channels.append(("time", f.bad_time, self.t))
        for name, bad, x in channels:
            if bad.any():
                i, text = self._bad(bad, name, x)
                if not parts:
                    value, at = float(x[i]), i
                parts.append(text)
        if parts:
            out.append(
                self._reason(
                    "invalid_data",
                    None,
                    Verdict.UNKNOWN,
                    value,
                    np.nan,
                    at,
                    "; ".join(parts),
                )
            )
        return out

    def _bad(self, bad: np.ndarray, name: str, x: np.ndarray) -> tuple[int, str]:
        """The sample to report for a non-finite channel (the worst moment if bad there)."""
        i = self.worst if bad[self.worst] else int(np.argmax(bad))
        text = f"{name} is {x[i]}, not a finite number"
        if len(bad) > 1:
            text += f"{self._when(i)} ({int(bad.sum())} of {len(bad)} samples)"
        return i, text

    def _when(self, i: int) -> str:
        if self.t is None:
            return ""
        if np.isfinite(self.t[i]):
            return f" at t = {self.t[i]:.3f} s"
        return f" at sample {i}"

    def _reason(
        self,
        criterion: str,
        wheel: str | None,
        verdict: Verdict,
        value: float,
        limit: float,
        i: int | None,
        message: str,
    ) -> Reason:
        time = None
        if i is not None and self.t is not None:
            time = float(self.t[i]) if np.isfinite(self.t[i]) else None
            if criterion != "invalid_data":
                message += self._when(i)
        return Reason(criterion, wheel, verdict, float(value), float(limit), message, time)


def _pick(x: np.ndarray, mask: np.ndarray, arg: Any) -> int:
    """Index of the extreme (np.argmin / np.argmax) of `x` among samples where `mask`."""
    fill = np.inf if arg is np.argmin else -np.inf
    return int(arg(np.where(mask, x, fill)))
