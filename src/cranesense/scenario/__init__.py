"""Scenarios: time profiles of the crane's inputs (drive torques, hoisting, wind) and faults."""

from cranesense.scenario.loading import load_scenario, parse_scenario, scenario_names
from cranesense.scenario.model import (
    GantrySettings,
    HoistSettings,
    ModelSettings,
    PayloadSettings,
    Profile,
    Scenario,
    TrackSettings,
    TrolleySettings,
    WindSettings,
)

__all__ = [
    "GantrySettings",
    "HoistSettings",
    "ModelSettings",
    "PayloadSettings",
    "Profile",
    "Scenario",
    "TrackSettings",
    "TrolleySettings",
    "WindSettings",
    "load_scenario",
    "parse_scenario",
    "scenario_names",
]
