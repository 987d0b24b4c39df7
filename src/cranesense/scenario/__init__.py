"""Scenario building: time profiles of the crane's inputs (torque ramps, wind) and faults.

The scenario file format itself lives in :mod:`cranesense.spec`.
"""

from cranesense.scenario.faults import (
    FaultError,
    PlantFaults,
    SensorFault,
    parse_fault,
    parse_faults,
)
from cranesense.scenario.files import scenario_toml
from cranesense.scenario.ramps import ramp_scenario, storm_ramp

__all__ = [
    "FaultError",
    "PlantFaults",
    "SensorFault",
    "parse_fault",
    "parse_faults",
    "ramp_scenario",
    "scenario_toml",
    "storm_ramp",
]
