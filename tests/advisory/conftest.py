"""Shared conditions of the advisory tests."""

from __future__ import annotations

import math

import pytest

from cranesense.advisory import Conditions

SETTLED = Conditions(
    wind_speed=20.0,
    intensity=0.05,
    direction=math.pi / 2,
    payload_mass=20000.0,
    settlement={"RR": 4e-4},
)
"""Where the limit binds on the preset: 0.4 mm settled rail, 20 m/s across the rails, 20 t."""

PAPER_HAZARD = Conditions(wind_speed=27.0, intensity=0.1, direction=0.0, payload_mass=20000.0)
"""The paper's hazardous case: Beaufort 10 along the girder, the 20 t gate."""


@pytest.fixture(scope="session")
def settled() -> Conditions:
    return SETTLED


@pytest.fixture(scope="session")
def paper_hazard() -> Conditions:
    return PAPER_HAZARD
