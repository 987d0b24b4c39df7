"""Shared helpers of the prototype tests: quiet cranes, still scenarios, period measurement."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.spec import CraneSpec, Scenario, parse_scenario
from cranesense.spec.crane import PORTAL_FIELDS

G = 9.80665


def still(**sections: object) -> Scenario:
    """No wind, both carriages braked, 20 t gate on 12 m of rope; sections override."""
    data: dict[str, object] = {
        "name": "still",
        "duration": 2.0,
        "output_rate": 100.0,
        "payload": {"mass": 20000.0, "rope_length": 12.0},
        "trolley": {"brake": True},
        "gantry": {"brake": True},
    }
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}  # type: ignore[dict-item]
        else:
            data[key] = value
    return parse_scenario(data)


def period(t: np.ndarray, signal: np.ndarray) -> float:
    """Mean period from the upward crossings of the signal's mid-range (interpolated)."""
    s = signal - 0.5 * (signal.max() + signal.min())
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    crossings = t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])
    assert crossings.size >= 2, "fewer than two periods in the signal"
    return float(np.mean(np.diff(crossings)))


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.fixture(scope="session")
def still_air(crane: CraneSpec) -> CraneSpec:
    """The preset in (almost) no air: the gate keeps its size, nothing damps the swing; on
    brakes that hold whatever the swing pulls (the closed forms hang it from a fixed point,
    and a 60 deg swing pulls the trolley harder than its braked wheels' friction)."""
    return crane.with_values(
        aerodynamics={"air_density": 1e-9},
        trolley={"adhesion": 10.0, "sliding_friction": 10.0},
        gantry={"adhesion": 10.0, "sliding_friction": 10.0},
    )


@pytest.fixture(scope="session")
def point_crane(crane: CraneSpec) -> CraneSpec:
    """No wind areas anywhere and no rolling resistance: a point-like load, a free trolley."""
    return crane.with_values(
        hoist={"lifting_beam_area_x": 0.0, "lifting_beam_area_y": 0.0},
        gate={"area_x": 0.0, "area_y": 0.0},
        trolley={"windward_area_x": 0.0, "windward_area_y": 0.0, "rolling_resistance": 0.0},
        gantry={"windward_area_y": 0.0},
    )


def without_portal(crane: CraneSpec) -> CraneSpec:
    """The crane with its girder rails on a rigid gantry (no portal model): for the trolley's
    own dynamics, apart from the portal's sway and rocking under it."""
    return crane.with_values(gantry=dict.fromkeys(PORTAL_FIELDS))


@pytest.fixture(scope="session")
def rigid_gantry(crane: CraneSpec) -> CraneSpec:
    """The preset without its portal (:func:`without_portal`)."""
    return without_portal(crane)
