"""Crane parameter sets: typed, in SI units, with the provenance of every value."""

from cranesense.spec.crane import (
    WHEELS,
    Aerodynamics,
    CraneSpec,
    Environment,
    Gantry,
    Gate,
    Hoist,
    SafetyLimits,
    Trolley,
    WheelRail,
)
from cranesense.spec.loading import SpecError, crane_presets, load_crane, parse_crane

__all__ = [
    "WHEELS",
    "Aerodynamics",
    "CraneSpec",
    "Environment",
    "Gantry",
    "Gate",
    "Hoist",
    "SafetyLimits",
    "SpecError",
    "Trolley",
    "WheelRail",
    "crane_presets",
    "load_crane",
    "parse_crane",
]
