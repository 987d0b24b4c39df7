"""The design factors, their default ranges and the ``NAME=MIN:MAX`` range syntax.

This module is the documented home of the design defaults (see ``docs/doe.md``). Every factor
is in SI units: N*m, kg, m/s, rad, m. The turbulence seed is a factor of every run too, but it
is drawn per run from the design's seed, never stratified (a seed has no order).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from cranesense.spec import CraneSpec


class DesignError(ValueError):
    """A design that cannot be made (bad range, run count, name); one line for the user."""


@dataclass(frozen=True)
class Factor:
    """One design factor: its column name, SI unit, lowest allowed value and meaning."""

    name: str
    unit: str
    description: str
    lowest: float = -math.inf
    positive: bool = False


FACTORS: tuple[Factor, ...] = (
    Factor("trolley_torque", "N*m", "trolley wheel torque reached after the ramp"),
    Factor("payload_mass", "kg", "hoisted gate mass (the lifting beam is the crane's)", 0.0),
    Factor("wind_speed", "m/s", "mean wind speed reached after the ramp", 0.0),
    Factor("wind_direction", "rad", "direction the wind blows towards, from +x"),
    Factor("rope_length", "m", "rope length (suspension point to load)", 0.0, positive=True),
    Factor("trolley_position", "m", "trolley's start position on its girder, from mid-span"),
)
"""The stratified factors, in design-table order (``seed`` comes after ``wind_direction``)."""
FACTOR_NAMES: tuple[str, ...] = tuple(f.name for f in FACTORS)
SEED = "seed"
DESIGN_COLUMNS: tuple[str, ...] = (
    "trolley_torque",
    "payload_mass",
    "wind_speed",
    "wind_direction",
    SEED,
    "rope_length",
    "trolley_position",
)
"""Columns of a design point, in the order of ``design.parquet`` (a dataset written before the
trolley position was a factor has no ``trolley_position``: its trolley started at mid-span)."""

PAPER_TORQUES: tuple[float, ...] = (7500.0, 10000.0, 13000.0)
"""The paper's trolley wheel torque levels [N*m] (section 3)."""
PAPER_LOADS: tuple[float, ...] = (0.0, 20000.0)
"""The paper's lifting loads [kg]: 0 and 20 t."""
PAPER_WINDS: tuple[float, ...] = (9.2, 12.3, 15.5, 19.0, 22.5, 26.5, 30.5, 35.0)
"""The paper's mean wind speeds [m/s]."""
PAPER_FACTORS: tuple[str, ...] = ("trolley_torque", "payload_mass", "wind_speed")
"""The factors the paper's design sets by level; the others are held at one value."""

DEFAULT_DIRECTION = 0.0
"""Wind direction of the paper design [rad]: along +x, as in the paper's hazardous case."""
DEFAULT_ROPE_LENGTH = 12.0
"""Rope length of the paper design [m] (the ``paper-hazard`` scenario's)."""
DEFAULT_TROLLEY_POSITION = 0.0
"""Trolley start of the paper design [m from mid-span]: the ramp scenario's, the trolley at
mid-span as in every run before the portal."""


@dataclass(frozen=True)
class Range:
    """A closed interval ``[low, high]``; ``low == high`` holds a factor at one value."""

    low: float
    high: float

    @property
    def fixed(self) -> bool:
        return self.low == self.high

    def to_json(self) -> list[float]:
        return [self.low, self.high]


def default_ranges(crane: CraneSpec) -> dict[str, Range]:
    """The factor ranges of a Latin hypercube when the command line gives none.

    Torque and wind are the paper's ranges (section 3); the load runs from the empty lifting
    beam to the crane's rated gate; the wind turns from following the trolley's travel (0) to
    against it (pi), which covers every direction for a crane symmetric about its x-z plane;
    the rope length is an assumed 8-16 m of a gate carried over a dam crest. The trolley starts
    anywhere from the low end of its travel range to the middle of it: the design's torque
    drives it towards ``+x``, about 4.5-6 m in the default 10 s, so the runs sweep the whole
    girder (a crane without a travel range keeps the trolley starting at mid-span).
    """
    travel = crane.trolley.travel_range
    start = (
        Range(float(travel[0]), 0.5 * (float(travel[0]) + float(travel[1])))
        if travel is not None
        else Range(DEFAULT_TROLLEY_POSITION, DEFAULT_TROLLEY_POSITION)
    )
    return {
        "trolley_torque": Range(7500.0, 13000.0),
        "payload_mass": Range(0.0, crane.gate.rated_mass),
        "wind_speed": Range(9.2, 35.0),
        "wind_direction": Range(0.0, math.pi),
        "rope_length": Range(8.0, 16.0),
        "trolley_position": start,
    }


def paper_ranges() -> dict[str, Range]:
    """The paper design's fixed factors (the three others are set by level)."""
    return {
        "wind_direction": Range(DEFAULT_DIRECTION, DEFAULT_DIRECTION),
        "rope_length": Range(DEFAULT_ROPE_LENGTH, DEFAULT_ROPE_LENGTH),
        "trolley_position": Range(DEFAULT_TROLLEY_POSITION, DEFAULT_TROLLEY_POSITION),
    }


_UNITS: dict[str, dict[str, float]] = {
    "payload_mass": {"kg": 1.0, "t": 1000.0},
    "wind_direction": {"rad": 1.0, "deg": math.pi / 180.0},
    "trolley_torque": {"n*m": 1.0, "nm": 1.0, "kn*m": 1000.0, "knm": 1000.0},
    "wind_speed": {"m/s": 1.0},
    "rope_length": {"m": 1.0},
    "trolley_position": {"m": 1.0},
}
_SPEC = re.compile(r"^\s*([A-Za-z_]+)\s*=\s*(.+?)\s*$")
_UNIT = re.compile(r"^(.*?[0-9.])\s*([A-Za-z*/]+)$")


def parse_range(text: str) -> tuple[str, Range]:
    """``NAME=MIN:MAX`` or ``NAME=VALUE``, with an optional unit after the numbers.

    The unit applies to both numbers: ``payload_mass=0:20t``, ``wind_direction=0:90deg``;
    without one the numbers are SI. Raises :class:`DesignError` on a bad name, number, unit,
    ``MIN > MAX`` or a value out of the factor's physical range.
    """
    match = _SPEC.match(text)
    if match is None:
        raise DesignError(f"--range {text!r}: expected NAME=MIN:MAX, e.g. wind_speed=9.2:35")
    name, value = match.group(1), match.group(2)
    if name == SEED:
        raise DesignError(f"--range {text!r}: the seed is drawn per run from --seed, not ranged")
    factor = next((f for f in FACTORS if f.name == name), None)
    if factor is None:
        raise DesignError(f"--range {text!r}: unknown factor {name!r} (one of {_names()})")
    scale = 1.0
    unit_match = _UNIT.match(value)
    if unit_match is not None:
        value, unit = unit_match.group(1), unit_match.group(2).lower()
        units = _UNITS[name]
        if unit not in units:
            raise DesignError(
                f"--range {text!r}: unit {unit_match.group(2)!r} is not one of {', '.join(units)}"
            )
        scale = units[unit]
    parts = value.split(":")
    try:
        if len(parts) not in (1, 2):
            raise ValueError
        numbers = [float(p) * scale for p in parts]
    except ValueError:
        raise DesignError(f"--range {text!r}: expected NAME=MIN:MAX with numbers") from None
    low, high = numbers[0], numbers[-1]
    if not all(math.isfinite(v) for v in numbers):
        raise DesignError(f"--range {text!r}: MIN and MAX must be finite")
    if low > high:
        raise DesignError(f"--range {text!r}: MIN {parts[0]} is greater than MAX {parts[-1]}")
    if low < factor.lowest or (factor.positive and low <= 0.0):
        bound = "positive" if factor.positive else f"at least {factor.lowest:g} {factor.unit}"
        raise DesignError(f"--range {text!r}: {name} must be {bound}")
    return name, Range(low, high)


def merge_ranges(base: Mapping[str, Range], overrides: Iterable[str]) -> dict[str, Range]:
    """``base`` with each ``NAME=MIN:MAX`` text applied; a factor given twice is an error."""
    out = dict(base)
    seen: set[str] = set()
    for text in overrides:
        name, rng = parse_range(text)
        if name in seen:
            raise DesignError(f"--range {text!r}: {name} is given twice")
        seen.add(name)
        out[name] = rng
    return out


def _names() -> str:
    return ", ".join(FACTOR_NAMES)
