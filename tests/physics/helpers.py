"""Helpers for the physics tests: scenarios and period measurement."""

from __future__ import annotations

import numpy as np

from cranesense.spec import Scenario, parse_scenario


def still_scenario(**sections: object) -> Scenario:
    """No wind, both carriages braked, 20 t gate on 12 m of rope; sections override."""
    data: dict[str, object] = {
        "name": "test",
        "duration": 20.0,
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
    """Mean period from the upward zero crossings of a zero-mean oscillation (interpolated)."""
    s = signal - 0.5 * (signal.max() + signal.min())
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    crossings = t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])
    assert crossings.size >= 2, "fewer than two periods in the signal"
    return float(np.mean(np.diff(crossings)))
