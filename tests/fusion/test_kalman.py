"""The Kalman filters against the analytic random walk, and their covariance over long runs."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.fusion.kalman import (
    ConstantVelocity,
    KalmanFilter,
    ScalarKalman,
    process_noise_for,
    random_walk_gain,
)


@pytest.mark.parametrize(("q", "r"), [(1e-4, 1.0), (0.5, 0.1), (2.5e-9, 2.5e-7)])
def test_random_walk_reaches_the_analytic_steady_state_gain(q, r):
    kf = KalmanFilter(F=[[1.0]], H=[[1.0]], Q=[[q]], R=[[r]], x0=[0.0], P0=[[100.0]])
    sk = ScalarKalman(q, r, 0.0, 100.0)
    for _ in range(20000):
        kf.predict()
        sk.predict()
        prior = kf.P[0, 0]
        kf.update(0.3)
        sk.update(0.3)
    gain = prior / (prior + r)
    assert gain == pytest.approx(random_walk_gain(q, r), rel=1e-6)
    assert sk.p == pytest.approx(kf.P[0, 0], rel=1e-9)
    # and the inverse used to tune the filters
    assert process_noise_for(random_walk_gain(q, r), r) == pytest.approx(q, rel=1e-6)


def test_covariance_stays_symmetric_positive_definite_over_a_long_run():
    rng = np.random.default_rng(0)
    dt = 0.01
    qa, r = 1e-6, 1e-10  # a precise sensor: where the naive update loses definiteness
    F = [[1.0, dt], [0.0, 1.0]]
    Q = qa * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    kf = KalmanFilter(F, [[1.0, 0.0]], Q, [[r]], [0.0, 0.0], np.eye(2))
    cv = ConstantVelocity(dt, qa, r)
    for k in range(50000):
        z = np.sin(0.9 * k * dt) * 0.05 + rng.normal(0, 1e-5)
        kf.predict()
        cv.predict()
        kf.update(z)
        cv.update(z)
        assert np.array_equal(kf.P, kf.P.T)
        if k % 1000 == 0:
            assert np.all(np.linalg.eigvalsh(kf.P) > 0)
            assert np.all(np.linalg.eigvalsh(cv.P) > 0)
    np.testing.assert_allclose(cv.P, kf.P, rtol=1e-6)
    assert cv.x == pytest.approx(kf.x[0], abs=1e-9)


def test_gate_refuses_an_outlier_and_leaves_the_state():
    sk = ScalarKalman(1e-4, 1e-2, 1.0, 1e-2)
    x, p = sk.x, sk.p
    assert not sk.update(50.0, gate=6.0)
    assert (sk.x, sk.p) == (x, p)
    assert sk.update(1.05, gate=6.0)


def test_angles_wrap():
    sk = ScalarKalman(1e-3, 1e-2, 3.1, 1e-2, angle=True)
    sk.update(-3.1)  # 0.08 rad away across +-pi, not 6.2
    assert abs(sk.x) > 3.1
