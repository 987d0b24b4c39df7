"""Tests of wind loads, spectra and turbulent wind-speed series."""

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import integrate, signal

from cranesense.physics.wind import (
    TURBULENCE_MODELS,
    beaufort_level,
    beaufort_sigma,
    davenport_spectrum,
    gust_series,
    height_factor,
    kaimal_spectrum,
    wind_force,
    wind_pressure,
)

FS = 10.0
LONG_TIME = np.arange(0.0, 7200.0, 1.0 / FS)  # 2 h at 10 Hz
MEAN = 20.0
INTENSITY = 0.15


def _loglog_slope(f: np.ndarray, s: np.ndarray, f_lo: float, f_hi: float) -> float:
    band = (f >= f_lo) & (f <= f_hi)
    return float(np.polyfit(np.log(f[band]), np.log(s[band]), 1)[0])


def test_physics_does_not_import_torch() -> None:
    code = "import sys, cranesense.physics.wind; print('torch' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


# --- steady loads ---------------------------------------------------------------------------


def test_wind_pressure_gbt3811() -> None:
    assert wind_pressure(20.0, 1.25) == 250.0
    # GB/T 3811: q = 0.625 v^2 for rho = 1.25 kg/m^3
    v = np.array([3.0, 13.9, 27.0, 55.0])
    np.testing.assert_allclose(wind_pressure(v, 1.25), 0.625 * v**2, rtol=1e-15)


def test_wind_force_steady() -> None:
    c, area, rho, v = 1.3, 7.5, 1.225, 27.0
    assert wind_force(v, area, c, rho) == c * wind_pressure(v, rho) * area
    assert wind_force(-v, area, c, rho) == -wind_force(v, area, c, rho)
    assert wind_force(0.0, area, c, rho) == 0.0


def test_wind_force_broadcasts_and_is_quadratic() -> None:
    u = np.array([-10.0, -1.0, 0.0, 2.0, 20.0])
    areas = np.array([[1.0], [2.0]])
    force = wind_force(u, areas, 1.2, 1.25)
    assert force.shape == (2, 5)
    np.testing.assert_allclose(force[1], 2.0 * force[0])
    np.testing.assert_array_equal(np.sign(force[0]), np.sign(u))
    assert force[0, 4] == pytest.approx(100.0 * force[0, 3], rel=1e-14)  # 10x speed, 100x force


def test_height_factor() -> None:
    assert abs(height_factor(10.0) - 1.0) < 1e-12
    assert abs(height_factor(30.0, reference_height=30.0) - 1.0) < 1e-12
    heights = np.array([0.0, 5.0, 10.0, 20.0, 50.0, 100.0])
    assert np.all(np.diff(height_factor(heights)) > 0)
    with pytest.raises(ValueError, match="-1"):
        height_factor(-1.0)


# --- spectra --------------------------------------------------------------------------------


def test_kaimal_integrates_to_variance() -> None:
    sigma, v, h = 3.0, 20.0, 30.0
    total, _ = integrate.quad(kaimal_spectrum, 0.0, np.inf, args=(sigma, v, h), limit=200)
    assert total == pytest.approx(sigma**2, rel=0.02)
    # closed form of the cumulative integral: sigma^2 [1 - (1 + 6 F L / V)^(-2/3)]
    f_top = 2.0
    partial, _ = integrate.quad(kaimal_spectrum, 0.0, f_top, args=(sigma, v, h))
    t_l = 8.1 * 0.7 * h / v
    assert partial == pytest.approx(sigma**2 * (1 - (1 + 6 * f_top * t_l) ** (-2 / 3)), rel=1e-8)


def test_kaimal_length_scale_capped_at_60m() -> None:
    f = np.logspace(-3, 1, 20)
    at_60 = kaimal_spectrum(f, 1.0, 15.0, 60.0)
    np.testing.assert_array_equal(kaimal_spectrum(f, 1.0, 15.0, 200.0), at_60)
    assert not np.allclose(kaimal_spectrum(f, 1.0, 15.0, 30.0), at_60)


def test_davenport_integrates_to_variance() -> None:
    sigma, u = 3.0, 20.0
    total, _ = integrate.quad(davenport_spectrum, 0.0, np.inf, args=(sigma, u), limit=200)
    assert total == pytest.approx(sigma**2, rel=0.01)
    # closed form of the cumulative integral: sigma^2 [1 - (1 + x^2)^(-1/3)]
    f_top = 0.05
    partial, _ = integrate.quad(davenport_spectrum, 0.0, f_top, args=(sigma, u))
    x = 1200.0 * f_top / u
    assert partial == pytest.approx(sigma**2 * (1 - (1 + x**2) ** (-1 / 3)), rel=1e-8)


def test_davenport_matches_reduced_form() -> None:
    # f S / (kappa U^2) = 4 x^2 / (1 + x^2)^(4/3) with kappa U^2 = sigma^2 / 6
    sigma, u = 2.0, 25.0
    f = np.logspace(-4, 1, 30)
    x = 1200.0 * f / u
    reduced = f * davenport_spectrum(f, sigma, u) / (sigma**2 / 6.0)
    np.testing.assert_allclose(reduced, 4 * x**2 / (1 + x**2) ** (4 / 3), rtol=1e-12)
    assert davenport_spectrum(0.0, sigma, u) == 0.0


@pytest.mark.parametrize(
    ("spectrum", "f_lo"),
    [
        (lambda f: kaimal_spectrum(f, 1.0, 20.0, 30.0), 5.0),
        (lambda f: davenport_spectrum(f, 1.0, 20.0), 2.0),  # x = 120 at 2 Hz
    ],
    ids=["kaimal", "davenport"],
)
def test_analytic_inertial_range_slope(spectrum, f_lo: float) -> None:
    f = np.logspace(np.log10(f_lo), np.log10(100 * f_lo), 50)
    assert _loglog_slope(f, spectrum(f), f_lo, 100 * f_lo) == pytest.approx(-5 / 3, abs=0.02)


# --- generated series -----------------------------------------------------------------------


@pytest.mark.parametrize("model", ["paper", "kaimal", "davenport"])
def test_long_series_mean_and_std(model: str) -> None:
    v = gust_series(model, LONG_TIME, MEAN, INTENSITY, seed=11)
    assert v.shape == LONG_TIME.shape
    assert np.mean(v) == pytest.approx(MEAN, rel=0.05)
    assert np.std(v) == pytest.approx(INTENSITY * MEAN, rel=0.05)


@pytest.mark.parametrize("model", ["kaimal", "davenport"])
def test_series_psd_slope(model: str) -> None:
    v = gust_series(model, LONG_TIME, MEAN, INTENSITY, seed=5)
    f, pxx = signal.welch(v, fs=FS, nperseg=4096)
    assert _loglog_slope(f, pxx, 0.5, 3.0) == pytest.approx(-5 / 3, abs=0.15)


def test_paper_series_is_band_limited() -> None:
    v = gust_series("paper", LONG_TIME, MEAN, INTENSITY, seed=3, paper_bandwidth=1.0)
    f, pxx = signal.welch(v, fs=FS, nperseg=4096)
    inside = np.mean(pxx[(f > 0.1) & (f < 0.9)])
    outside = np.mean(pxx[f > 1.5])
    assert outside < 1e-3 * inside
    # flat in band: the PSD level is sigma^2 / bandwidth
    assert inside == pytest.approx((INTENSITY * MEAN) ** 2 / 1.0, rel=0.1)


def test_same_seed_identical_different_seed_different() -> None:
    t = np.arange(0.0, 60.0, 0.01)
    for model in ("paper", "kaimal", "davenport"):
        a = gust_series(model, t, MEAN, INTENSITY, seed=42)
        b = gust_series(model, t, MEAN, INTENSITY, seed=42)
        c = gust_series(model, t, MEAN, INTENSITY, seed=43)
        np.testing.assert_array_equal(a, b)
        assert not np.allclose(a, c)


def test_none_returns_mean_exactly() -> None:
    t = np.linspace(0.0, 10.0, 1001)
    np.testing.assert_array_equal(gust_series("none", t, MEAN, INTENSITY, seed=1), MEAN)
    ramp = np.linspace(9.2, 27.0, t.size)
    out = gust_series("none", t, ramp, INTENSITY, seed=1)
    np.testing.assert_array_equal(out, ramp)
    assert out is not ramp


def test_ramp_mean_gives_relative_fluctuation_of_intensity() -> None:
    ramp = np.linspace(10.0, 30.0, LONG_TIME.size)
    v = gust_series("kaimal", LONG_TIME, ramp, INTENSITY, seed=8)
    ratio = v / ramp - 1.0
    assert abs(np.mean(ratio)) < 0.1 * INTENSITY
    assert np.std(ratio) == pytest.approx(INTENSITY, rel=0.05)


def test_short_runs_keep_honest_variance() -> None:
    # normalised by the spectrum's variance, not the sample std: over seeds, one instant has
    # the full variance while a 5 s window, missing the slow part of Davenport turbulence,
    # varies clearly less (sample-std scaling would make every window's std exactly sigma)
    t = np.arange(0.0, 5.0, 0.1)
    runs = np.array([gust_series("davenport", t, MEAN, INTENSITY, seed=s) for s in range(2000)])
    assert np.std(runs[:, 0]) == pytest.approx(INTENSITY * MEAN, rel=0.1)
    assert np.mean(np.std(runs, axis=1)) < 0.7 * INTENSITY * MEAN


def test_negative_speeds_are_not_clipped() -> None:
    t = np.arange(0.0, 600.0, 0.1)
    v = gust_series("paper", t, 5.0, 1.0, seed=2)
    assert np.min(v) < 0.0


def test_frequencies_stop_at_f_max() -> None:
    v = gust_series("kaimal", LONG_TIME, MEAN, INTENSITY, seed=4, f_max=1.0)
    f, pxx = signal.welch(v, fs=FS, nperseg=4096)
    assert np.max(pxx[f > 1.5]) < 1e-3 * np.mean(pxx[(f > 0.5) & (f < 0.9)])
    # still unit theoretical variance after the cut
    assert np.std(v) == pytest.approx(INTENSITY * MEAN, rel=0.05)


# --- errors ---------------------------------------------------------------------------------


def test_unknown_model_raises() -> None:
    t = np.arange(0.0, 1.0, 0.1)
    with pytest.raises(ValueError, match="'vonkarman'") as info:
        gust_series("vonkarman", t, MEAN, INTENSITY, seed=0)
    for name in TURBULENCE_MODELS:
        assert name in str(info.value)


def test_negative_intensity_raises() -> None:
    t = np.arange(0.0, 1.0, 0.1)
    with pytest.raises(ValueError, match=r"-0\.25"):
        gust_series("kaimal", t, MEAN, -0.25, seed=0)


def test_bad_time_grid_raises() -> None:
    with pytest.raises(ValueError, match="uniform"):
        gust_series("kaimal", np.array([0.0, 0.1, 0.3, 0.4]), MEAN, INTENSITY, seed=0)
    with pytest.raises(ValueError, match="shape"):
        gust_series("kaimal", np.arange(0.0, 1.0, 0.1), np.ones(3), INTENSITY, seed=0)


# --- Beaufort -------------------------------------------------------------------------------


def test_beaufort_level() -> None:
    assert beaufort_level(27.0) == 10
    assert beaufort_level(35.0) == 12
    assert beaufort_level(0.0) == 0
    assert beaufort_level(8.0) == 5  # a lower bound belongs to its level
    assert beaufort_level(math.nextafter(8.0, 0.0)) == 4


def test_beaufort_sigma() -> None:
    assert beaufort_sigma(5) == 0.2
    assert beaufort_sigma(12) == 4.0
    sigmas = [beaufort_sigma(n) for n in range(5, 13)]
    np.testing.assert_allclose(np.diff(sigmas), (4.0 - 0.2) / 7)
    for bad in (4, 13):
        with pytest.raises(ValueError, match=str(bad)):
            beaufort_sigma(bad)


def test_speed_factor_profiles() -> None:
    from cranesense.physics.wind import speed_factor

    assert speed_factor("none", 30.0, 10.0) == 1.0
    assert abs(speed_factor("gbt3811", 30.0, 10.0) ** 2 - height_factor(30.0)) < 1e-12
    assert abs(speed_factor("power", 40.0, 10.0, 0.5) - 2.0) < 1e-12
    assert speed_factor("power", 10.0, 10.0) == 1.0
    with pytest.raises(ValueError, match="height_profile"):
        speed_factor("log", 30.0, 10.0)
