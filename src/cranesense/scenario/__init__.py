"""Scenario building: time profiles of the crane's inputs (torque ramps, wind) and faults.

The scenario file format itself lives in :mod:`cranesense.spec`.
"""

from cranesense.scenario.ramps import ramp_scenario

__all__ = ["ramp_scenario"]
