"""Checks that a scenario asks only what its crane can do. SI units (m)."""

from __future__ import annotations

from cranesense.spec.crane import CraneSpec
from cranesense.spec.loading import SpecError
from cranesense.spec.scenario import Scenario


def check_fits(crane: CraneSpec, scenario: Scenario) -> None:
    """Raise :class:`SpecError` (one line) where a carriage starts outside its travel range,
    or the scenario engages rail clamps or a storm pin the crane does not have."""
    ga, where = crane.gantry, f"scenario {scenario.name!r}"
    if scenario.gantry.rail_clamps and (ga.clamp_count == 0 or ga.clamp_force == 0):
        raise SpecError(f"{where}: gantry.rail_clamps = true, but crane {crane.name!r} has none")
    if scenario.gantry.storm_pin and ga.storm_pin_force == 0:
        raise SpecError(f"{where}: gantry.storm_pin = true, but crane {crane.name!r} has none")
    for name, travel, start in (
        ("trolley", crane.trolley.travel_range, scenario.trolley.position0),
        ("gantry", crane.gantry.travel_range, scenario.gantry.position0),
    ):
        if travel is not None and not travel[0] <= start <= travel[1]:
            raise SpecError(
                f"{where}: {name}.position0 = {start:g} m is outside the "
                f"{name}'s travel range [{travel[0]:g}, {travel[1]:g}] m of crane {crane.name!r}"
            )
