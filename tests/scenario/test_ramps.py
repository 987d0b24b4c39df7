"""The paper-style ramp scenario."""

from __future__ import annotations

import pytest

from cranesense.scenario import ramp_scenario


def test_ramp_reaches_its_values_and_holds():
    sc = ramp_scenario(27.0, 11000.0, 20000.0, direction=0.5, duration=10.0)
    assert sc.trolley.torque(0.0) == 0.0
    assert sc.trolley.torque(1.5) == pytest.approx(5500.0)
    assert sc.trolley.torque(9.0) == 11000.0
    assert sc.wind.mean_speed(0.0) == pytest.approx(0.34 * 27.0)
    assert sc.wind.mean_speed(5.0) == 27.0
    assert sc.wind.direction == 0.5
    assert sc.payload.mass == 20000.0


def test_short_ramp_is_cut_to_the_duration():
    sc = ramp_scenario(10.0, 1000.0, 0.0, duration=1.0)
    assert sc.trolley.torque(1.0) == 1000.0
