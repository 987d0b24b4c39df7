"""Shared fixtures for the safety tests: the real preset limits and an easy nominal load."""

import pytest

from cranesense.spec import WHEELS, SafetyLimits, load_crane

N0 = 80_000.0
"""Nominal wheel load [N]; fractions of it are exact in binary floating point."""


@pytest.fixture(scope="session")
def limits() -> SafetyLimits:
    return load_crane().safety


@pytest.fixture
def nominal() -> dict[str, float]:
    return dict.fromkeys(WHEELS, N0)


def loads_with(**changes: float) -> dict[str, float]:
    """Wheel loads at nominal except the given signed fractional changes, e.g. ``FR=-0.2``."""
    return {w: N0 + changes.get(w, 0.0) * N0 for w in WHEELS}
