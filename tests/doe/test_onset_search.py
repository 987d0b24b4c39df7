"""doe.envelope.onset_wind_speeds: the scan and bisection over directions, with a known onset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.doe.envelope import onset_wind_speeds


def _speed(run) -> float:
    return float(run.scenario.name.split("-")[1])  # ramp-<wind>-<torque>-<mass>


def test_the_first_unsafe_speed_is_found_within_the_tolerance(crane):
    onsets = {0.0: 13.3, math.pi / 2: 5.1}
    seen: list[float] = []

    def unsafe(run) -> bool:
        seen.append(_speed(run))
        theta = run.scenario.wind.direction
        return _speed(run) >= onsets[min(onsets, key=lambda t: abs(t - theta))]

    found = onset_wind_speeds(
        crane, [0.0, math.pi / 2, math.pi], [20.0, 20.0, 0.0], 0.0, 0.0, unsafe,
        step=4.0, tolerance=0.25, duration=0.2,
    )  # fmt: skip
    assert 13.3 <= found[0] <= 13.3 + 0.25
    assert 5.1 <= found[1] <= 5.1 + 0.25
    assert math.isinf(found[2])  # nothing searched
    assert max(seen) == pytest.approx(20.0)  # the upper bound itself is run


def test_nothing_unsafe_is_inf_and_bad_arguments_raise(crane):
    found = onset_wind_speeds(crane, [0.0], [9.0], 0.0, 0.0, lambda r: False, duration=0.2)
    assert np.isinf(found).all()
    with pytest.raises(ValueError, match="same length"):
        onset_wind_speeds(crane, [0.0, 1.0], [9.0], 0.0, 0.0, lambda r: False)
    with pytest.raises(ValueError, match="positive"):
        onset_wind_speeds(crane, [0.0], [9.0], 0.0, 0.0, lambda r: False, step=0.0)
