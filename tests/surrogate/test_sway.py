"""The portal's sway columns: the modes' filters against closed forms, streaming against runs,
and a surrogate that feeds them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.surrogate import (
    FEATURE_SETS,
    Dataset,
    DatasetError,
    Stepper,
    SurrogateRegressor,
    load_model,
    save_model,
)
from cranesense.surrogate.sway import SWAY_CHANNELS, SWAY_COLUMNS, PortalSway, SwayFilter
from tests.surrogate.conftest import TINY

TABLE1X = FEATURE_SETS["table1x"]
RATE = 50.0
MODES = PortalSway(0.8, 0.02, 1.2, 0.05, beam_mass=1500.0)


def _inputs(n: int, **columns: np.ndarray | float) -> np.ndarray:
    """Raw Table 1 channels, all zero but ``columns``."""
    x = np.zeros((n, len(TABLE1X)))
    for name, value in columns.items():
        x[:, TABLE1X.index(name)] = value
    return x


def test_a_step_of_wind_rings_the_mode_at_its_frequency_with_its_overshoot():
    """Unit-gain second-order step response: overshoot exp(-zeta pi / sqrt(1 - zeta^2)),
    oscillation at the damped frequency."""
    sway = SwayFilter(MODES, TABLE1X, RATE)
    n = int(40 * RATE)
    # wind along +x starting at rest in calm air, then 20 m/s: drive 400 (m/s)^2
    speed = np.where(np.arange(n) > 0, 20.0, 0.0)
    y = sway.run(_inputs(n, wind_speed=speed))
    along_x, along_y = y[:, 0], y[:, 3]
    np.testing.assert_allclose(along_y, 0.0, atol=1e-9 * 400.0)  # no wind across the y mode
    zeta = MODES.damping_x
    overshoot = math.exp(-zeta * math.pi / math.sqrt(1 - zeta * zeta))
    assert along_x.max() / 400.0 - 1.0 == pytest.approx(overshoot, rel=0.02)
    # mean-crossings of the ringing: half a damped period apart
    ring = along_x - 400.0
    crossings = np.nonzero(np.diff(np.sign(ring[1:])))[0]
    half = np.diff(crossings).mean() / RATE
    damped = MODES.frequency_x * math.sqrt(1 - zeta * zeta)
    assert half == pytest.approx(0.5 / damped, abs=1.0 / RATE)


def test_a_carriage_accelerating_steadily_loads_the_mode_by_its_acceleration():
    """s H(s) on the speed: a speed ramp a t settles at a (unit DC gain on the acceleration)."""
    sway = SwayFilter(MODES, TABLE1X, RATE)
    t = np.arange(int(150 * RATE)) / RATE  # the ramp's start rings down by e^-15
    y = sway.run(_inputs(t.size, trolley_speed=0.05 * t, gantry_speed=-0.02 * t))
    # prewarping keeps the resonance exact and costs the derivative (w dt / 2)^2 / 3 at DC
    for col, accel, f in ((1, 0.05, MODES.frequency_x), (4, -0.02, MODES.frequency_y)):
        prewarp = (math.pi * f / RATE) ** 2 / 3
        assert y[-1, col] == pytest.approx(accel * (1 - prewarp), rel=1e-4)
    # a carriage at constant speed does not load the frame at all
    steady = sway.run(_inputs(100, trolley_speed=0.5))
    np.testing.assert_allclose(steady[:, 1], 0.0, atol=1e-12)


def test_a_run_starts_at_rest_under_its_first_sample():
    sway = SwayFilter(MODES, TABLE1X, RATE)
    x = _inputs(200, wind_speed=15.0, wind_direction=math.pi / 3, payload_mass=20000.0, phi=0.01)
    y = sway.run(x)
    drive = MODES.drives(x[:1], TABLE1X)[0]
    expected = drive * np.array([1, 0, 1, 1, 0, 1])
    np.testing.assert_allclose(y, np.broadcast_to(expected, y.shape), rtol=1e-12, atol=1e-9)
    assert drive[5] == pytest.approx(21500.0 * 0.01)  # the beam hangs with the gate


def test_streaming_rows_matches_each_run_from_its_first_sample():
    rng = np.random.default_rng(4)
    n_rows, steps = 3, 300
    runs = []
    for _ in range(n_rows):
        x = _inputs(steps)
        for name in SWAY_CHANNELS:
            x[:, TABLE1X.index(name)] = rng.normal(size=steps).cumsum() * 0.1 + rng.normal()
        runs.append(x)
    batch = SwayFilter(MODES, TABLE1X, RATE)
    got = np.empty((n_rows, steps, len(SWAY_COLUMNS)))
    stream = SwayFilter(MODES, TABLE1X, RATE)
    stream.grow(n_rows)
    # row 2 starts 50 samples late; a late row is started at rest by ``fresh``
    for k in range(steps):
        rows = np.array([0, 1, 2]) if k >= 50 else np.array([0, 1])
        fresh = np.array([k == 0, k == 0, k == 50])[: rows.size]
        x = np.stack([runs[r][k if r < 2 else k - 50] for r in rows])
        got[rows, k] = stream.step(rows, x, fresh)
    for r in range(2):
        want = batch.run(runs[r])
        np.testing.assert_allclose(got[r], want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    want = batch.run(runs[2][: steps - 50])
    np.testing.assert_allclose(got[2, 50:], want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


def test_bad_modes_and_missing_channels_are_refused():
    with pytest.raises(ValueError, match="frequency_y"):
        PortalSway(0.8, 0.02, 0.0, 0.02)
    with pytest.raises(ValueError, match="damping_x"):
        PortalSway(0.8, -0.1, 1.2, 0.02)
    with pytest.raises(ValueError, match="gantry_speed"):
        SwayFilter(MODES, tuple(c for c in TABLE1X if c != "gantry_speed"), RATE)
    assert PortalSway.from_manifest({"crane_spec": {"trolley": {}}}) is None


@pytest.fixture(scope="module")
def sway_model(corner_dataset):
    return SurrogateRegressor(features="table1x", max_iter=20, seed=3, **TINY).fit(corner_dataset)


def test_a_corner_model_feeds_the_sway_of_its_crane(sway_model, corner_dataset):
    gantry = corner_dataset.manifest["crane_spec"]["gantry"]
    assert sway_model.sway_ == PortalSway.from_manifest(corner_dataset.manifest)
    assert sway_model.sway_.frequency_x == gantry["sway_frequency_x"]
    assert sway_model.inputs_[-len(SWAY_COLUMNS) :] == SWAY_COLUMNS
    assert sway_model.arch_.n_inputs == len(sway_model.inputs_)
    off = SurrogateRegressor(features="table1x", max_iter=1, sway_inputs="off", **TINY)
    assert off.fit(corner_dataset).sway_ is None
    six = SurrogateRegressor(features="table1x", outputs="trolley", max_iter=1, **TINY)
    assert six.fit(corner_dataset).sway_ is None  # auto: only with the corner loads
    with pytest.raises(ValueError, match="sway_inputs"):
        SurrogateRegressor(features="doe3", sway_inputs="on", max_iter=1, **TINY).fit(
            corner_dataset
        )
    spec = {k: v for k, v in corner_dataset.manifest["crane_spec"].items() if k != "gantry"}
    no_portal = Dataset(**{**corner_dataset.__dict__, "manifest": {"crane_spec": spec}})
    with pytest.raises(DatasetError, match="has no portal"):
        SurrogateRegressor(features="table1x", sway_inputs="on", max_iter=1, **TINY).fit(no_portal)


def test_a_sway_model_streams_as_it_predicts_and_round_trips(sway_model, corner_dataset, tmp_path):
    runs = corner_dataset.arrays(sway_model.features_, sway_model.split_.test[:2])
    steps = min(a.shape[0] for a in runs)
    want = [p[:steps] for p in sway_model.predict([a[:steps] for a in runs])]
    back = load_model(save_model(sway_model, tmp_path / "m"))
    assert back.sway_ == sway_model.sway_ and back.inputs_ == sway_model.inputs_
    stepper = Stepper(back, n_cranes=2)
    got = np.stack([stepper.update(np.stack([a[k] for a in runs])) for k in range(steps)], axis=1)
    # float32 network: agreement to float32 resolution of each output's scale
    scale = np.abs(np.concatenate(want)).max(axis=0)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g / scale, w / scale, rtol=0, atol=1e-4)
