"""Faults of the real crane that its digital prototype does not know about.

A :class:`PlantFaults` says how the emulated plant differs from the model: track settlement per
wheel, a heavier (or larger) gate than declared, a changed wheel stiffness, and sensor faults.
``parse_fault("settlement=RL:0.005")`` reads the command-line form. SI units: m, kg, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from cranesense.spec import WHEELS, CraneSpec, Scenario

SENSOR_FAULTS: tuple[str, ...] = ("bias", "drift", "dropout", "dead", "stuck", "spike")
"""Sensor fault kinds: a constant ``bias``, a ``drift`` (value per second), ``dropout`` (a
fraction of readings lost), ``dead`` (no readings), ``stuck`` (the last value repeats), ``spike``
(a fraction of readings replaced by value-sized outliers)."""


class FaultError(ValueError):
    """A fault specification that cannot be parsed or is out of range."""


@dataclass(frozen=True)
class SensorFault:
    """One faulty sensor channel from ``start`` [s] on."""

    channel: str
    kind: str
    value: float = 0.0
    start: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_FAULTS:
            raise FaultError(
                f"unknown sensor fault {self.kind!r}; choose {', '.join(SENSOR_FAULTS)}"
            )
        if not math.isfinite(self.value) or not math.isfinite(self.start):
            raise FaultError(f"sensor fault {self.kind} on {self.channel}: non-finite value")


@dataclass(frozen=True)
class PlantFaults:
    """How the plant differs from the model.

    Attributes
    ----------
    settlement
        Rail settlement under each wheel [m] (positive: the rail is lower).
    payload_factor
        True hoisted gate mass over the declared one (1.2: a 20% heavier gate).
    area_factor
        True gate windward areas over the spec's.
    stiffness_factor
        True wheel (frame) stiffness over the spec's.
    sensors
        Sensor faults.
    onset
        Plant time [s] from which the mechanical faults are present (moves starting earlier run
        on the healthy crane).
    """

    settlement: dict[str, float] = field(default_factory=dict)
    payload_factor: float = 1.0
    area_factor: float = 1.0
    stiffness_factor: float = 1.0
    sensors: tuple[SensorFault, ...] = ()
    onset: float = 0.0

    @property
    def mechanical(self) -> bool:
        """Whether the crane itself (not only its sensors) differs from the model."""
        return (
            any(v != 0.0 for v in self.settlement.values())
            or self.payload_factor != 1.0
            or self.area_factor != 1.0
            or self.stiffness_factor != 1.0
        )

    def label(self) -> str:
        """A short description, e.g. ``settlement RL 5 mm``."""
        parts = [f"settlement {w} {1e3 * v:g} mm" for w, v in self.settlement.items() if v]
        if self.payload_factor != 1.0:
            parts.append(f"gate mass x{self.payload_factor:g}")
        if self.area_factor != 1.0:
            parts.append(f"gate area x{self.area_factor:g}")
        if self.stiffness_factor != 1.0:
            parts.append(f"wheel stiffness x{self.stiffness_factor:g}")
        parts += [f"{s.kind} on {s.channel}" for s in self.sensors]
        return ", ".join(parts) or "fault-free"

    def crane(self, crane: CraneSpec) -> CraneSpec:
        """The plant's true crane spec."""
        if self.stiffness_factor == 1.0:
            return crane
        if self.stiffness_factor <= 0.0:
            raise FaultError(f"stiffness factor must be positive, got {self.stiffness_factor}")
        w = crane.wheels
        # the frame dominates the series stiffness: scale the total by scaling both parts
        return crane.with_values(
            wheels={
                "hertz_stiffness": w.hertz_stiffness * self.stiffness_factor,
                "frame_stiffness": w.frame_stiffness * self.stiffness_factor,
            }
        )

    def scenario(self, scenario: Scenario, crane: CraneSpec) -> Scenario:
        """The plant's true version of a declared scenario (settled track, true gate)."""
        changes: dict[str, object] = {}
        if any(self.settlement.values()):
            changes["track"] = {"settlement": dict(self.settlement)}
        pay: dict[str, object] = {}
        if self.payload_factor != 1.0:
            pay["mass"] = scenario.payload.mass * self.payload_factor
        if self.area_factor != 1.0:
            ax = (
                scenario.payload.area_x
                if scenario.payload.area_x is not None
                else crane.gate.area_x
            )
            ay = (
                scenario.payload.area_y
                if scenario.payload.area_y is not None
                else crane.gate.area_y
            )
            pay |= {"area_x": ax * self.area_factor, "area_y": ay * self.area_factor}
        if pay:
            changes["payload"] = pay
        return scenario.replace(**changes) if changes else scenario

    def merged(self, other: PlantFaults) -> PlantFaults:
        """Both sets of faults (``other`` wins where both set a factor)."""
        return replace(
            self,
            settlement={**self.settlement, **other.settlement},
            payload_factor=other.payload_factor
            if other.payload_factor != 1.0
            else self.payload_factor,
            area_factor=other.area_factor if other.area_factor != 1.0 else self.area_factor,
            stiffness_factor=(
                other.stiffness_factor if other.stiffness_factor != 1.0 else self.stiffness_factor
            ),
            sensors=(*self.sensors, *other.sensors),
        )


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FaultError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise FaultError(f"{what}: {text!r} is not finite")
    return value


def parse_fault(text: str) -> PlantFaults:
    """One ``--fault`` value.

    Forms: ``settlement=RL:0.005`` (m; several wheels ``RL:0.005,FR:0.002``), ``gate-mass=1.2``,
    ``gate-area=1.3``, ``stiffness=0.8`` (factors), ``sensor=rail_gap_RL:stuck[:VALUE[:START]]``.

    Raises
    ------
    FaultError
        With a one-line reason.
    """
    key, sep, value = text.partition("=")
    key = key.strip().lower()
    if not sep or not value.strip():
        raise FaultError(f"fault {text!r}: expected NAME=VALUE, e.g. settlement=RL:0.005")
    if key == "settlement":
        out: dict[str, float] = {}
        for item in value.split(","):
            wheel, colon, amount = item.partition(":")
            wheel = wheel.strip().upper()
            if wheel not in WHEELS or not colon:
                raise FaultError(
                    f"settlement {item!r}: expected WHEEL:METRES with WHEEL in {WHEELS}"
                )
            s = _number(amount, f"settlement of {wheel}")
            if abs(s) > 0.05:
                raise FaultError(f"settlement of {wheel} must be within +-0.05 m, got {s}")
            out[wheel] = s
        return PlantFaults(settlement=out)
    if key in ("gate-mass", "gate-area", "stiffness"):
        f = _number(value, key)
        if not 0.1 <= f <= 5.0:
            raise FaultError(f"{key} factor must be within 0.1-5, got {f}")
        name = {"gate-mass": "payload_factor", "gate-area": "area_factor"}.get(
            key, "stiffness_factor"
        )
        return PlantFaults(**{name: f})
    if key == "sensor":
        parts = value.split(":")
        if len(parts) < 2:
            raise FaultError(f"sensor fault {value!r}: expected CHANNEL:KIND[:VALUE[:START]]")
        nums = [_number(p, "sensor fault") for p in parts[2:4]]
        return PlantFaults(sensors=(SensorFault(parts[0], parts[1].lower(), *nums),))
    raise FaultError(
        f"unknown fault {key!r}; choose settlement, gate-mass, gate-area, stiffness or sensor"
    )


def parse_faults(texts: list[str] | tuple[str, ...], onset: float = 0.0) -> PlantFaults:
    """Several ``--fault`` values combined, present from ``onset`` [s]."""
    out = PlantFaults()
    for t in texts:
        out = out.merged(parse_fault(t))
    return replace(out, onset=onset)
