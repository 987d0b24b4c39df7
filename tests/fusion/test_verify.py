"""The verification window and the three-consecutive-cycles rule."""

from __future__ import annotations

import numpy as np

from cranesense.fusion.verify import ConsecutiveRule, WindowError, project_on_balance


def test_two_cycles_over_epsilon_do_not_trigger_three_do():
    rule = ConsecutiveRule(epsilon=0.1, n=3)
    assert [rule.push(e) for e in (0.2, 0.2, 0.05, 0.2, 0.2)] == [False] * 5
    assert rule.push(0.2) is True


def test_window_averages_noise_but_not_an_offset():
    rng = np.random.default_rng(1)
    noise, offset = WindowError(30, 0.9), WindowError(30, 0.9)
    for _ in range(60):
        e_noise = noise.push(rng.normal(0.0, 0.03, 3))
        e_off = offset.push(0.1 + rng.normal(0.0, 0.03, 3))
    assert e_noise < 0.05
    assert 0.07 < e_off < 0.13


def test_window_ignores_channels_without_data():
    w = WindowError(5, 0.5)
    assert w.push(np.array([0.2, np.nan])) == 0.2


def test_projection_satisfies_the_force_balance_and_stays_non_negative():
    out = project_on_balance(np.array([10.0, 20.0, 30.0, 40.0]), 120.0)
    assert out.sum() == 120.0
    assert np.all(project_on_balance(np.array([0.0, 1.0, 50.0, 50.0]), 80.0) >= 0.0)


def test_projection_keeps_a_lifted_wheel_at_zero():
    out = project_on_balance(np.array([150.0, 0.0, 0.0, 140.0]), 300.0)
    assert out[1] == out[2] == 0.0 and out.sum() == 300.0
