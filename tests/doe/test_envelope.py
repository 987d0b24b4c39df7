"""The safe operating envelope and the lift-off search."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.doe.envelope import liftoff_wind_speed, operating_envelope, wind_sweep

SHORT = {"duration": 4.0}


def test_envelope_grid_shape_and_trends(crane):
    env = operating_envelope(crane, [0.0, 20.0, 40.0], [0.0, 13000.0], [0.0, 20000.0], **SHORT)
    assert env.ratio.shape == (2, 3, 2)
    assert np.all((env.ratio > 0) & (env.ratio <= 1.0 + 1e-9))
    # standing still in calm air: the wheels keep their nominal load
    assert env.ratio[:, 0, 0] == pytest.approx([1.0, 1.0], abs=1e-3)
    # a gale unloads more than calm air at full torque; with the gate, steadily so
    assert np.all(env.ratio[:, -1, 1] < env.ratio[:, 0, 1])
    assert np.all(np.diff(env.ratio[1, :, 1]) < 0)
    data = env.to_json()
    assert np.array(data["min_wheel_load_ratio"]).shape == (2, 3, 2)


def test_liftoff_search_brackets_the_onset(crane):
    # a light, tall trolley that a lateral gale can tip
    tippy = crane.with_values(
        trolley={"mass": 3000.0, "cp_height": 3.0, "windward_area_y": 30.0, "inertia_roll": 4000.0}
    )
    speed = liftoff_wind_speed(tippy, 0.0, 0.0, np.pi / 2, highest=80.0, step=10.0, **SHORT)
    assert speed is not None
    at, below = wind_sweep(tippy, [speed, speed - 1.0], 0.0, 0.0, np.pi / 2, **SHORT)
    assert at <= 0.0 < below


def test_no_liftoff_within_a_low_ceiling(crane):
    assert liftoff_wind_speed(crane, 13000.0, 20000.0, 0.0, highest=20.0, **SHORT) is None
