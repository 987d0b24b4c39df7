"""The crane parameter set.

All values are SI: m, kg, N, N/m, N*s/m, kg*m^2, Pa, m^2, rad. Each field declares its unit in
``json_schema_extra["unit"]``; a crane file that states a unit must state exactly that one.
Positions on the trolley are measured from the centre of the wheel rectangle at rail-top level:
``x`` forward (front = +x), ``y`` to the left (the ``L`` wheels), ``z`` up. Positions on the
gantry from the centre of its four corners at ground-rail level: ``x`` across the ground rails
(rail ``A`` at ``-span/2``, ``B`` at ``+span/2``; the trolley's ``x`` is from mid-span), ``y``
along them (end ``1`` at ``-base/2``, ``2`` at ``+base/2``), ``z`` up.
"""

from __future__ import annotations

import hashlib
import json
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

WHEELS: tuple[str, ...] = ("FL", "FR", "RL", "RR")
"""Trolley wheel names: front (+x) / rear, left (+y) / right."""

CORNERS: tuple[str, ...] = ("A1", "A2", "B1", "B2")
"""Gantry corners (one bogie each): rail ``A`` at -x, ``B`` at +x; end ``1`` at -y, ``2`` at +y."""

HEIGHT_PROFILES: tuple[str, ...] = ("none", "gbt3811", "power")
"""Wind speed height profiles: the scenario's speed everywhere, the GB/T 3811 style pressure
factor, a power law."""


def _q(unit: str, description: str, **bounds: float) -> Any:
    return Field(description=description, json_schema_extra={"unit": unit}, **bounds)


class _Group(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


TravelRange = tuple[float, float]
"""``[min, max]`` of a carriage's position along its rails [m]."""


def _check_range(travel: TravelRange | None) -> TravelRange | None:
    if travel is not None and not travel[0] < travel[1]:
        raise ValueError("min must be below max")
    return travel


class Buffer(_Group):
    """An end buffer at each end of a carriage's travel: a spring-damper with a stroke.

    The buffer's face sits at the end of the travel range. Beyond ``stroke`` the buffer is
    solid and the carriage meets the end stop (``stop_stiffness``).
    """

    type: str = "cellular polyurethane"
    stiffness: Annotated[float, _q("N/m", "buffer spring rate", gt=0)]
    damping: Annotated[float, _q("N*s/m", "buffer damping coefficient", ge=0)]
    stroke: Annotated[float, _q("m", "usable buffer stroke", gt=0)]
    height: Annotated[float, _q("m", "buffer axis above the carriage's rail top", ge=0)]
    rated_speed: Annotated[float, _q("m/s", "impact speed the buffer is rated for", gt=0)]
    stop_stiffness: Annotated[
        float, _q("N/m", "stiffness of the end stop behind a solid buffer", gt=0)
    ] = 1.0e8


class Trolley(_Group):
    mass: Annotated[float, _q("kg", "trolley mass without the hoisted load", gt=0)]
    rail_gauge: Annotated[float, _q("m", "distance between the two girder rails (along y)", gt=0)]
    wheelbase: Annotated[float, _q("m", "distance between front and rear axles (along x)", gt=0)]
    wheel_radius: Annotated[float, _q("m", "running wheel radius", gt=0)]
    cm_height: Annotated[float, _q("m", "centre of mass above rail top", ge=0)]
    cm_offset_x: Annotated[float, _q("m", "centre of mass ahead of the wheel-rectangle centre")] = (
        0.0
    )
    cm_offset_y: Annotated[float, _q("m", "centre of mass left of the wheel-rectangle centre")] = (
        0.0
    )
    inertia_pitch: Annotated[float, _q("kg*m^2", "moment of inertia about y through the CoM", gt=0)]
    inertia_roll: Annotated[float, _q("kg*m^2", "moment of inertia about x through the CoM", gt=0)]
    windward_area_x: Annotated[float, _q("m^2", "area facing a wind along x", ge=0)]
    windward_area_y: Annotated[float, _q("m^2", "area facing a wind along y", ge=0)]
    cp_height: Annotated[float, _q("m", "wind centre of pressure above rail top", ge=0)]
    sheave_height: Annotated[float, _q("m", "height above rail top where the rope acts", ge=0)]
    sheave_offset_x: Annotated[float, _q("m", "rope suspension point ahead of the centre")] = 0.0
    sheave_offset_y: Annotated[float, _q("m", "rope suspension point left of the centre")] = 0.0
    driven_wheels: tuple[Literal["FL", "FR", "RL", "RR"], ...] = ("RL", "RR")
    braked_wheels: tuple[Literal["FL", "FR", "RL", "RR"], ...] | None = None
    max_speed: Annotated[float, _q("m/s", "rated travel speed the drive holds", gt=0)]
    adhesion: Annotated[
        float, _q("1", "wheel-rail adhesion coefficient: traction limit, static brake hold", ge=0)
    ]
    sliding_friction: Annotated[
        float | None, _q("1", "kinetic friction of a braked wheel sliding on the rail", ge=0)
    ] = None
    travel_range: Annotated[
        TravelRange | None, _q("m", "[min, max] position along the rails (None: unbounded)")
    ] = None
    buffer: Buffer | None = None
    rolling_resistance: Annotated[float, _q("1", "rolling resistance coefficient", ge=0)]
    lateral_friction: Annotated[float, _q("1", "lateral wheel-rail friction coefficient", ge=0)]
    lateral_creep_speed: Annotated[
        float, _q("m/s", "slip speed at which lateral friction saturates", gt=0)
    ] = 1.0e-3

    @model_validator(mode="after")
    def _check(self) -> Trolley:
        if len(set(self.driven_wheels)) != len(self.driven_wheels):
            raise ValueError(f"driven_wheels repeats a wheel: {list(self.driven_wheels)}")
        braked = self.braked_wheels or ()
        if len(set(braked)) != len(braked):
            raise ValueError(f"braked_wheels repeats a wheel: {list(braked)}")
        return self

    _travel = field_validator("travel_range")(classmethod(lambda cls, v: _check_range(v)))

    @property
    def brakes(self) -> tuple[str, ...]:
        """The braked wheels (the driven ones where the file names none)."""
        return self.driven_wheels if self.braked_wheels is None else self.braked_wheels

    @property
    def kinetic_friction(self) -> float:
        """Sliding friction of a braked wheel (the adhesion where the file gives none)."""
        return self.adhesion if self.sliding_friction is None else self.sliding_friction


class WheelRail(_Group):
    hertz_stiffness: Annotated[
        float, _q("N/m", "tangent stiffness of one wheel-rail contact", gt=0)
    ]
    frame_stiffness: Annotated[
        float, _q("N/m", "local vertical stiffness of the trolley frame at one wheel", gt=0)
    ]
    damping_ratio: Annotated[float, _q("1", "contact damping, fraction of critical", ge=0)]
    flange_clearance: Annotated[
        float, _q("m", "lateral free play per side before flange contact", ge=0)
    ]
    flange_stiffness: Annotated[float, _q("N/m", "lateral stiffness of flange contact", gt=0)]
    lateral_stiffness: Annotated[
        float, _q("N/m", "lateral stiffness of the whole trolley on its rails before slip", gt=0)
    ]

    @property
    def stiffness(self) -> float:
        """Vertical stiffness per wheel: Hertz contact in series with the frame [N/m]."""
        return 1.0 / (1.0 / self.hertz_stiffness + 1.0 / self.frame_stiffness)


class Gantry(_Group):
    mass: Annotated[float, _q("kg", "girder, legs and travel machinery (moves along y)", gt=0)]
    wheel_radius: Annotated[float, _q("m", "gantry travel wheel radius", gt=0)]
    adhesion: Annotated[float, _q("1", "wheel-rail adhesion coefficient", ge=0)]
    driven_fraction: Annotated[float, _q("1", "share of the weight on driven wheels", gt=0, le=1)]
    max_speed: Annotated[float, _q("m/s", "rated travel speed the drive holds", gt=0)]
    rolling_resistance: Annotated[float, _q("1", "rolling resistance coefficient", ge=0)]
    windward_area_x: Annotated[
        float, _q("m^2", "structure area facing a wind along x (across the rails)", ge=0)
    ] = 0.0
    windward_area_y: Annotated[float, _q("m^2", "structure area facing a wind along y", ge=0)]
    sliding_friction: Annotated[
        float | None, _q("1", "kinetic friction of a braked wheel sliding on the rail", ge=0)
    ] = None
    braked_fraction: Annotated[
        float | None, _q("1", "share of the wheels braked, the same at every corner", ge=0, le=1)
    ] = None
    clamp_count: Annotated[int, _q("1", "rail clamps", ge=0)] = 0
    clamp_force: Annotated[float, _q("N", "holding force of one rail clamp", ge=0)] = 0.0
    storm_pin_force: Annotated[
        float, _q("N", "force at which the storm pin shears (0: no pin)", ge=0)
    ] = 0.0
    travel_range: Annotated[
        TravelRange | None, _q("m", "[min, max] position along the rails (None: unbounded)")
    ] = None
    buffer: Buffer | None = None
    rail_height: Annotated[
        float, _q("m", "girder rail top above the ground rails (the trolley's elevation)", gt=0)
    ]
    # the portal: all of these or none (an older file without them has no portal model)
    span: Annotated[
        float | None, _q("m", "distance between the two ground rails A and B (along x)", gt=0)
    ] = None
    base: Annotated[
        float | None,
        _q("m", "distance between the two bogies of one leg, ends 1 and 2 (along y)", gt=0),
    ] = None
    cm_height: Annotated[
        float | None, _q("m", "structure's centre of mass above the ground rails", gt=0)
    ] = None
    cp_height_x: Annotated[
        float | None,
        _q("m", "height of the wind resultant on the structure for wind along x", gt=0),
    ] = None
    cp_height_y: Annotated[
        float | None,
        _q("m", "height of the wind resultant on the structure for wind along y", gt=0),
    ] = None
    sway_frequency_x: Annotated[
        float | None, _q("Hz", "first sway frequency of the portal across the rails (x)", gt=0)
    ] = None
    sway_frequency_y: Annotated[
        float | None, _q("Hz", "first sway frequency of the portal along the rails (y)", gt=0)
    ] = None
    sway_damping_x: Annotated[
        float | None, _q("1", "damping of the sway across the rails, fraction of critical", ge=0)
    ] = None
    sway_damping_y: Annotated[
        float | None, _q("1", "damping of the sway along the rails, fraction of critical", ge=0)
    ] = None
    corner_wheels: Annotated[int | None, _q("1", "travel wheels at each corner", ge=1)] = None
    corner_stiffness: Annotated[
        float | None,
        _q("N/m", "vertical stiffness of one corner: wheels, bogie and leg in series", gt=0),
    ] = None
    corner_damping_ratio: Annotated[
        float, _q("1", "damping of a corner support, fraction of critical", ge=0)
    ] = 0.05

    _travel = field_validator("travel_range")(classmethod(lambda cls, v: _check_range(v)))

    @model_validator(mode="after")
    def _check_portal(self) -> Gantry:
        given = [f for f in PORTAL_FIELDS if getattr(self, f) is not None]
        if given and len(given) != len(PORTAL_FIELDS):
            missing = [f for f in PORTAL_FIELDS if getattr(self, f) is None]
            raise ValueError(
                f"gantry.{given[0]} = {getattr(self, given[0])!r} is given but "
                f"gantry.{missing[0]} is not: the portal needs all of {list(PORTAL_FIELDS)}"
            )
        if given and self.cm_height >= self.rail_height:
            raise ValueError(
                f"gantry.cm_height = {self.cm_height!r} must be below "
                f"gantry.rail_height = {self.rail_height!r} (the girder carries the top)"
            )
        return self

    @property
    def has_portal(self) -> bool:
        """True where the file describes the portal (span, base, sway, corners)."""
        return self.span is not None

    @property
    def brakes(self) -> float:
        """Share of the wheels braked (the driven share where the file gives none)."""
        return self.driven_fraction if self.braked_fraction is None else self.braked_fraction

    @property
    def kinetic_friction(self) -> float:
        """Sliding friction of a braked wheel (the adhesion where the file gives none)."""
        return self.adhesion if self.sliding_friction is None else self.sliding_friction


PORTAL_FIELDS: tuple[str, ...] = (
    "span",
    "base",
    "cm_height",
    "cp_height_x",
    "cp_height_y",
    "sway_frequency_x",
    "sway_frequency_y",
    "sway_damping_x",
    "sway_damping_y",
    "corner_wheels",
    "corner_stiffness",
)
"""The ``[gantry]`` values the portal model needs, all together."""


class Hoist(_Group):
    lifting_beam_mass: Annotated[float, _q("kg", "lifting beam and hook, always hoisted", ge=0)]
    lifting_beam_area_x: Annotated[
        float, _q("m^2", "lifting beam area facing a wind along x", ge=0)
    ]
    lifting_beam_area_y: Annotated[
        float, _q("m^2", "lifting beam area facing a wind along y", ge=0)
    ]
    drum_radius: Annotated[float, _q("m", "hoist drum radius", gt=0)]
    reeving: Annotated[int, _q("1", "rope falls carrying the load", ge=1)]


class Gate(_Group):
    rated_mass: Annotated[float, _q("kg", "mass of the gate the crane handles", gt=0)]
    area_x: Annotated[float, _q("m^2", "gate area facing a wind along x", ge=0)]
    area_y: Annotated[float, _q("m^2", "gate area facing a wind along y", ge=0)]


class Aerodynamics(_Group):
    air_density: Annotated[float, _q("kg/m^3", "air density", gt=0)]
    drag_coefficient_gate: Annotated[float, _q("1", "wind force coefficient of the gate", ge=0)]
    drag_coefficient_trolley: Annotated[
        float, _q("1", "wind force coefficient of the trolley", ge=0)
    ]
    drag_coefficient_gantry: Annotated[float, _q("1", "wind force coefficient of the gantry", ge=0)]
    reference_height: Annotated[float, _q("m", "height at which the scenario wind is given", gt=0)]
    height_profile: Literal["none", "gbt3811", "power"] = "none"
    profile_exponent: Annotated[
        float, _q("1", "exponent of the power-law profile v(z) = v_ref (z / z_ref)**a", ge=0)
    ] = 0.14

    @property
    def height_factor(self) -> bool:
        """True where the wind speed varies with height (the older ``height_factor`` key)."""
        return self.height_profile != "none"


class SafetyLimits(_Group):
    wheel_load_warning: Annotated[float, _q("1", "wheel-load change that warns", gt=0, lt=1)]
    wheel_load_alarm: Annotated[float, _q("1", "wheel-load change that alarms", gt=0, le=1)]
    lateral_offset_limit: Annotated[float, _q("m", "largest lateral trolley offset", gt=0)]
    vertical_lift_tolerance: Annotated[float, _q("m", "largest vertical lift of the CoM", ge=0)]
    runaway_overspeed: Annotated[
        float, _q("1", "speed above the rated travel speed that is a runaway", gt=0)
    ] = 0.10
    moving_speed: Annotated[
        float, _q("m/s", "carriage speed read as moving (a braked carriage must not)", gt=0)
    ] = 0.02
    brake_margin_warning: Annotated[
        float, _q("1", "holding over wind force along the rails that warns", gt=1)
    ] = 1.2
    brake_margin_alarm: Annotated[
        float, _q("1", "holding over wind force along the rails that is DANGER", gt=0)
    ] = 1.0
    gust_window: Annotated[
        float, _q("s", "running mean that makes a gust of the measured wind (WMO: 3 s)", gt=0)
    ] = 3.0
    rail_gap_tolerance: Annotated[
        float, _q("m", "accuracy of a rail-gap sensor; a gap beyond it is a lifted wheel", gt=0)
    ] = 0.002
    wheel_load_tolerance: Annotated[
        float, _q("1", "accuracy of a wheel load cell, share of the nominal load", gt=0)
    ] = 0.05
    disagreement_cycles: Annotated[
        int, _q("1", "verification cycles an estimate may disagree with a sensor", ge=1)
    ] = 3
    corner_load_warning: Annotated[
        float, _q("1", "corner-load change against its static load that warns", gt=0, lt=1)
    ] = 0.50
    corner_load_alarm: Annotated[
        float, _q("1", "corner-load change against its static load that alarms", gt=0, le=1)
    ] = 0.75
    stability_margin_warning: Annotated[
        float, _q("1", "stabilising over overturning moment that warns", gt=1)
    ] = 1.0 / 0.9
    stability_margin_alarm: Annotated[
        float, _q("1", "stabilising over overturning moment at or below which it is DANGER", gt=0)
    ] = 1.0

    @model_validator(mode="after")
    def _check(self) -> SafetyLimits:
        if self.brake_margin_warning <= self.brake_margin_alarm:
            raise ValueError(
                f"brake_margin_warning ({self.brake_margin_warning}) must exceed "
                f"brake_margin_alarm ({self.brake_margin_alarm})"
            )
        if self.wheel_load_alarm <= self.wheel_load_warning:
            raise ValueError(
                f"wheel_load_alarm ({self.wheel_load_alarm}) must exceed "
                f"wheel_load_warning ({self.wheel_load_warning})"
            )
        if self.corner_load_alarm <= self.corner_load_warning:
            raise ValueError(
                f"corner_load_alarm ({self.corner_load_alarm}) must exceed "
                f"corner_load_warning ({self.corner_load_warning})"
            )
        if self.stability_margin_warning <= self.stability_margin_alarm:
            raise ValueError(
                f"stability_margin_warning ({self.stability_margin_warning}) must exceed "
                f"stability_margin_alarm ({self.stability_margin_alarm})"
            )
        return self


class Advisory(_Group):
    """Operating advice: the operators' wind alarm and the look-ahead that sizes torque and speed.

    Optional in a crane file: a file without ``[advisory]`` gets these defaults.
    """

    pre_alarm_wind: Annotated[
        float, _q("m/s", "wind speed that switches the pre-alarm on (empty reference load)", gt=0)
    ] = 16.0
    alarm_wind: Annotated[
        float, _q("m/s", "in-service wind limit: the alarm, stop operation (reference load)", gt=0)
    ] = 20.0
    switch_on_delay: Annotated[
        float, _q("s", "time above a threshold before the stage switches on", ge=0)
    ] = 5.0
    switch_off_delay: Annotated[
        float, _q("s", "time below a threshold before the stage clears", ge=0)
    ] = 60.0
    reference_area_per_mass: Annotated[
        float,
        _q("m^2/kg", "wind area per hoisted mass the thresholds assume", gt=0),
    ] = 1.2e-3
    horizon: Annotated[float, _q("s", "look-ahead horizon of the advice", gt=0)] = 10.0
    probability: Annotated[
        float, _q("1", "share of gust realizations that must stay inside the limits", gt=0, le=1)
    ] = 0.9
    seeds: Annotated[int, _q("1", "gust realizations simulated per candidate", ge=1)] = 8
    trolley_torque_max: Annotated[
        float, _q("N*m", "largest total trolley drive torque the advice considers", gt=0)
    ] = 13000.0
    gantry_torque_max: Annotated[
        float, _q("N*m", "largest total gantry drive torque the advice considers", gt=0)
    ] = 60000.0
    torque_ramp: Annotated[
        float, _q("s", "time the drive takes to reach a commanded torque", gt=0)
    ] = 1.0
    turbulence: Literal["paper", "kaimal", "davenport"] = "kaimal"
    window: Annotated[float, _q("s", "wind history the mean and gust statistics use", gt=0)] = 60.0
    refresh: Annotated[float, _q("s", "shortest time between two advices of a crane", gt=0)] = 1.0

    @model_validator(mode="after")
    def _check(self) -> Advisory:
        if self.alarm_wind <= self.pre_alarm_wind:
            raise ValueError(
                f"alarm_wind ({self.alarm_wind}) must exceed pre_alarm_wind ({self.pre_alarm_wind})"
            )
        return self


class Environment(_Group):
    gravity: Annotated[float, _q("m/s^2", "gravitational acceleration", gt=0)] = 9.80665


_NOT_PHYSICS = frozenset({"name", "description", "safety", "advisory"})


class CraneSpec(_Group):
    """A gantry crane's parameter set.

    ``provenance`` maps each dotted key (``"trolley.mass"``) to where its value comes from:
    ``"paper"``, ``"GB/T 3811"``, ``"assumed: ..."`` or ``"user file"``.
    """

    name: str
    description: str = ""
    trolley: Trolley
    wheels: WheelRail
    gantry: Gantry
    hoist: Hoist
    gate: Gate
    aerodynamics: Aerodynamics
    safety: SafetyLimits
    environment: Environment = Environment()
    advisory: Advisory = Advisory()
    provenance: dict[str, str] = Field(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _older_keys(cls, data: Any) -> Any:
        return migrate_older_keys(data) if isinstance(data, dict) else data

    @model_validator(mode="after")
    def _check_trolley_on_span(self) -> CraneSpec:
        span, travel = self.gantry.span, self.trolley.travel_range
        if span is not None and travel is not None and max(-travel[0], travel[1]) >= span / 2:
            raise ValueError(
                f"trolley.travel_range = {list(travel)} reaches beyond the ground rails "
                f"at +-{span / 2:g} m (gantry.span = {span:g})"
            )
        return self

    def values(self) -> dict[str, Any]:
        """Every value, keyed as in a crane file, without provenance."""
        return self.model_dump(mode="json", exclude={"provenance"})

    def spec_hash(self) -> str:
        """SHA-256 of the physical values: identifies the physics a run or a model used.

        Names, descriptions, provenance and the judging thresholds (``safety`` and any
        ``advisory`` group) are left out: changing a limit does not change a simulation, so
        it must not invalidate datasets and trained models.
        """
        physical = {k: v for k, v in self.values().items() if k not in _NOT_PHYSICS}
        text = json.dumps(physical, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def with_values(self, **groups: dict[str, Any]) -> CraneSpec:
        """A copy with some values replaced, e.g. ``with_values(trolley={"mass": 9e3})``.

        Replaced values get the provenance ``"override"``; the original is not changed.
        """
        data = self.model_dump()
        provenance = dict(self.provenance)
        for group, changes in groups.items():
            if group not in data or not isinstance(data[group], dict):
                raise KeyError(f"no parameter group {group!r}")
            for key, value in changes.items():
                if key not in data[group]:
                    raise KeyError(f"no parameter {group}.{key}")
                data[group][key] = value
                provenance[f"{group}.{key}"] = "override"
        data["provenance"] = provenance
        return CraneSpec.model_validate(data)


def _plain(value: Any) -> Any:
    """A ``{value, unit, source}`` table's value (older keys are not unwrapped by the loader)."""
    return value["value"] if isinstance(value, dict) and "value" in value else value


def migrate_older_keys(data: dict[str, Any]) -> dict[str, Any]:
    """Read the keys of older crane files into today's, without changing their meaning.

    * ``[aerodynamics] trolley_elevation`` (the girder rail's height) is ``[gantry]
      rail_height``; a file giving both must give the same value.
    * ``[aerodynamics] height_factor = false`` is ``height_profile = "none"``, ``true`` is
      ``"gbt3811"`` (the factor it switched on); a file giving both must agree.

    Returns a new mapping; ``data`` is not changed. Raises ValueError naming the keys where
    an older and a newer key disagree.
    """
    aero = data.get("aerodynamics")
    if not isinstance(aero, dict) or not ("trolley_elevation" in aero or "height_factor" in aero):
        return data
    out = dict(data)
    aero = dict(aero)
    out["aerodynamics"] = aero
    if "trolley_elevation" in aero:
        elevation = _plain(aero.pop("trolley_elevation"))
        gantry = dict(out.get("gantry") or {})
        if "rail_height" in gantry and _plain(gantry["rail_height"]) != elevation:
            raise ValueError(
                f"aerodynamics.trolley_elevation = {elevation!r} disagrees with "
                f"gantry.rail_height = {_plain(gantry['rail_height'])!r} (give rail_height only)"
            )
        gantry.setdefault("rail_height", elevation)
        out["gantry"] = gantry
    if "height_factor" in aero:
        flag = _plain(aero.pop("height_factor"))
        if not isinstance(flag, bool):
            raise ValueError(f"aerodynamics.height_factor = {flag!r}: must be true or false")
        profile = "gbt3811" if flag else "none"
        if "height_profile" in aero and _plain(aero["height_profile"]) != profile:
            raise ValueError(
                f"aerodynamics.height_factor = {str(flag).lower()} disagrees with "
                f"height_profile = {_plain(aero['height_profile'])!r} (give height_profile only)"
            )
        aero.setdefault("height_profile", profile)
    return out
