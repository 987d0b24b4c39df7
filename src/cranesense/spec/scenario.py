"""The scenario: what the crane is asked to do and what the weather does.

SI units: s, Hz, kg, m, rad, rad/s, N*m, m/s. Profiles are piecewise linear in time, given as
``[[t, value], ...]`` with ascending ``t``, held constant before the first and after the last point.
"""

from __future__ import annotations

import itertools
import math
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_serializer,
    model_validator,
)

TURBULENCE = Literal["none", "paper", "kaimal", "davenport"]
SWING = Literal["exact", "linear", "cubic"]


class Profile(BaseModel):
    """A piecewise-linear time profile ``[[t, value], ...]``."""

    model_config = ConfigDict(frozen=True)
    points: tuple[tuple[float, float], ...]

    @field_validator("points", mode="before")
    @classmethod
    def _coerce(cls, value: object) -> object:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return ((0.0, float(value)),)
        return value

    @field_validator("points")
    @classmethod
    def _check(cls, points: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
        if not points:
            raise ValueError("a profile needs at least one [t, value] point")
        times = [p[0] for p in points]
        if any(b < a for a, b in itertools.pairwise(times)):
            raise ValueError(f"profile times must be ascending, got {times}")
        if any(not (math.isfinite(t) and math.isfinite(v)) for t, v in points):
            raise ValueError("profile values must be finite")
        return points

    @model_serializer
    def _as_list(self) -> list[list[float]]:
        # serialise as the file form [[t, value], ...]
        return [list(p) for p in self.points]

    @classmethod
    def constant(cls, value: float) -> Profile:
        return cls(points=((0.0, float(value)),))

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        """The profile's value at time(s) ``t``."""
        pts = np.asarray(self.points, dtype=float)
        return np.interp(t, pts[:, 0], pts[:, 1])

    def maximum(self) -> float:
        return max(v for _, v in self.points)


def _profile_field(default: float = 0.0):
    return Field(default_factory=lambda: Profile.constant(default))


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    @field_validator("*", mode="before")
    @classmethod
    def _profiles(cls, value: object, info) -> object:
        field = cls.model_fields.get(info.field_name)
        if field is not None and field.annotation is Profile:
            if isinstance(value, Profile) or (isinstance(value, dict) and "points" in value):
                return value
            return {"points": value}
        return value


class PayloadSettings(_Section):
    mass: Annotated[float, Field(ge=0, description="hoisted gate mass [kg] (lifting beam added)")]
    rope_length: Annotated[float, Field(gt=0, description="rope length at t=0 [m]")]
    theta0: Annotated[float, Field(ge=-1.5, le=1.5, description="swing along x [rad]")] = 0.0
    phi0: Annotated[float, Field(ge=-1.5, le=1.5, description="swing along y [rad]")] = 0.0
    theta_rate0: float = 0.0
    phi_rate0: float = 0.0
    area_x: Annotated[float | None, Field(ge=0, description="gate area facing x wind [m^2]")] = None
    area_y: Annotated[float | None, Field(ge=0, description="gate area facing y wind [m^2]")] = None


class TrolleySettings(_Section):
    brake: bool = False
    torque: Profile = _profile_field()
    position0: float = 0.0
    speed0: float = 0.0


class GantrySettings(_Section):
    brake: bool = True
    torque: Profile = _profile_field()
    position0: float = 0.0
    speed0: float = 0.0
    rail_clamps: bool = False
    storm_pin: bool = False


class HoistSettings(_Section):
    speed: Profile = _profile_field()


class WindSettings(_Section):
    mean_speed: Profile = _profile_field()
    direction: float = 0.0
    turbulence: TURBULENCE = "none"
    intensity: Annotated[float, Field(ge=0, le=1)] = 0.0
    paper_bandwidth: Annotated[float, Field(gt=0, description="[Hz]")] = 1.0


class TrackSettings(_Section):
    settlement: dict[Literal["FL", "FR", "RL", "RR"], float] = Field(default_factory=dict)
    adhesion_factor: Annotated[
        float,
        Field(gt=0, le=1, description="rail state: multiplies adhesion and sliding friction"),
    ] = 1.0

    @field_validator("settlement")
    @classmethod
    def _finite(cls, value: dict[str, float]) -> dict[str, float]:
        for wheel, s in value.items():
            if not math.isfinite(s) or abs(s) > 0.1:
                raise ValueError(f"settlement of {wheel} must be within +-0.1 m, got {s}")
        return value

    def of(self, wheel: str) -> float:
        return float(self.settlement.get(wheel, 0.0))


class ModelSettings(_Section):
    swing: SWING = "exact"


class Scenario(BaseModel):
    """One crane operation: the input profiles, wind, track state and initial conditions."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    duration: Annotated[float, Field(gt=0, le=86400, description="[s]")]
    output_rate: Annotated[float, Field(gt=0, le=10000, description="[Hz]")] = 100.0
    seed: Annotated[int, Field(ge=0)] = 0
    crane: str | None = None
    payload: PayloadSettings
    trolley: TrolleySettings = TrolleySettings()
    gantry: GantrySettings = GantrySettings()
    hoist: HoistSettings = HoistSettings()
    wind: WindSettings = WindSettings()
    track: TrackSettings = TrackSettings()
    model: ModelSettings = ModelSettings()

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        if self.duration * self.output_rate < 1:
            raise ValueError(
                f"duration {self.duration} s at output_rate {self.output_rate} Hz gives no sample"
            )
        return self

    def replace(self, **changes: object) -> Scenario:
        """A validated copy with fields or ``section={...}`` changed; self is unchanged."""
        data = self.model_dump()
        for key, value in changes.items():
            if isinstance(value, dict) and isinstance(data.get(key), dict):
                data[key] = {**data[key], **value}
            else:
                data[key] = value
        return Scenario.model_validate(data)
