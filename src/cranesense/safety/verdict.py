"""Safety verdicts and the records that explain them.

Verdicts are advisory; cranesense is not a certified safety function.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any


class Verdict(str, enum.Enum):  # noqa: UP042 (the public API names str + Enum)
    """Outcome of the safety criteria, ordered by :attr:`severity`."""

    SAFE = "SAFE"
    WARNING = "WARNING"
    DANGER = "DANGER"
    UNKNOWN = "UNKNOWN"

    @property
    def severity(self) -> int:
        """Rank: SAFE 0, WARNING 1, DANGER 2, UNKNOWN 3 (unknown is never better than safe)."""
        return _SEVERITY[self.value]

    @classmethod
    def from_severity(cls, severity: int) -> Verdict:
        """The verdict with the given rank."""
        return _BY_SEVERITY[int(severity)]

    def __str__(self) -> str:
        return self.value


_SEVERITY = {"SAFE": 0, "WARNING": 1, "DANGER": 2, "UNKNOWN": 3}
_BY_SEVERITY = {rank: Verdict(name) for name, rank in _SEVERITY.items()}


def worst(verdicts: Iterable[Verdict]) -> Verdict:
    """The most severe of `verdicts`; SAFE when there are none."""
    return max(verdicts, key=lambda v: v.severity, default=Verdict.SAFE)


@dataclass(frozen=True)
class Reason:
    """One criterion that fired.

    Attributes
    ----------
    criterion : str
        Stable id: ``wheel_load_warning``, ``wheel_load_alarm``, ``lift_off``,
        ``lateral_offset``, ``vertical_lift``, ``invalid_data``; the storm criteria
        ``runaway``, ``brake_margin``, ``buffer_impact``, ``wind_limit``; the portal criteria
        ``corner_load_warning``, ``corner_load_alarm``, ``corner_lift_off``,
        ``stability_margin``.
    wheel : str or None
        Wheel name for wheel criteria, the corner (``A1`` .. ``B2``) for corner criteria,
        else None.
    verdict : Verdict
        What this criterion alone implies.
    value : float
        Indicator value: fraction for wheel-load change, N for lift-off, m for offsets.
    limit : float
        The limit it was compared with (NaN where there is none).
    message : str
        A sentence for people.
    time : float or None
        When the value occurred [s]; None for a single sample.
    """

    criterion: str
    wheel: str | None
    verdict: Verdict
    value: float
    limit: float
    message: str
    time: float | None = None

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict; non-finite numbers become None."""
        return {
            "criterion": self.criterion,
            "wheel": self.wheel,
            "verdict": self.verdict.value,
            "value": _num(self.value),
            "limit": _num(self.limit),
            "message": self.message,
            "time": _num(self.time),
        }


@dataclass(frozen=True)
class Assessment:
    """The safety verdict for a sample or a run, with the state that led to it.

    State fields (``wheel_loads``, ``wheel_load_change``, ``lateral_offset``,
    ``vertical_lift``, ``time``) are those at the worst moment; the ``*_min`` and
    ``*_max`` fields are taken over the whole run (ignoring non-finite samples). ``storm``
    summarises the carriages and the wind where the storm criteria were applied
    (:func:`cranesense.safety.storm_criteria.assess_operation`).
    """

    verdict: Verdict
    reasons: tuple[Reason, ...]
    nominal_wheel_load: dict[str, float]
    wheel_loads: dict[str, float]
    wheel_load_change: dict[str, float]
    lateral_offset: float
    vertical_lift: float
    time: float | None
    wheel_load_min: dict[str, float]
    wheel_load_change_max: dict[str, float]
    lateral_offset_max: float
    vertical_lift_max: float
    storm: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (``json.dumps`` works on it; non-finite numbers become None)."""
        return {
            "verdict": self.verdict.value,
            "nominal_wheel_load": _nums(self.nominal_wheel_load),
            "wheel_load_min": _nums(self.wheel_load_min),
            "wheel_load_change_max": _nums(self.wheel_load_change_max),
            "lateral_offset_max": _num(self.lateral_offset_max),
            "vertical_lift_max": _num(self.vertical_lift_max),
            "reasons": [r.to_json() for r in self.reasons],
            "worst_time": _num(self.time),
            "state": {
                "wheel_loads": _nums(self.wheel_loads),
                "wheel_load_change": _nums(self.wheel_load_change),
                "lateral_offset": _num(self.lateral_offset),
                "vertical_lift": _num(self.vertical_lift),
            },
            **({} if self.storm is None else {"storm": _clean(self.storm)}),
        }


def _clean(x: Any) -> Any:
    """Non-finite numbers to None, through dicts and lists."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, float):
        return _num(x)
    return x


def _num(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def _nums(d: dict[str, float]) -> dict[str, float | None]:
    return {k: _num(v) for k, v in d.items()}
