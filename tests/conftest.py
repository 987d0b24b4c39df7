"""Shared fixtures: the preset crane and cranes without aerodynamic or friction losses."""

from __future__ import annotations

import pytest

from cranesense.spec import CraneSpec, load_crane


@pytest.fixture(scope="session")
def crane() -> CraneSpec:
    return load_crane("hydropower-150t")


@pytest.fixture(scope="session")
def still_crane(crane: CraneSpec) -> CraneSpec:
    """The preset with no aerodynamic area on the hoisted load (an undamped pendulum)."""
    return crane.with_values(
        hoist={"lifting_beam_area_x": 0.0, "lifting_beam_area_y": 0.0},
        gate={"area_x": 0.0, "area_y": 0.0},
    )
