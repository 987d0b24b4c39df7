"""Wind loads and turbulent wind-speed series.

Units are SI throughout: speeds in m/s, air density in kg/m^3, pressure in Pa, area in m^2,
force in N, height and length in m, time in s, frequency in Hz, one-sided power spectral
densities in m^2/s^2/Hz.

Turbulence is generated with the spectral representation method (Shinozuka & Deodatis 1991),
evaluated with an inverse real FFT. Spectra: the paper's band-limited Gaussian noise (eq. 11),
Kaimal (IEC 61400-1) and Davenport.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

TURBULENCE_MODELS: tuple[str, ...] = ("none", "paper", "kaimal", "davenport")
"""Valid ``model`` names for :func:`gust_series`."""

_BEAUFORT_LOWER_BOUNDS: tuple[float, ...] = (
    0.3, 1.6, 3.4, 5.5, 8.0, 10.8, 13.9, 17.2, 20.8, 24.5, 28.5, 32.7,
)  # fmt: skip
# lower bound of Beaufort 1..12, 10-min mean at 10 m

_MIN_FFT_SIZE = 4096


def _out(value: np.ndarray) -> np.ndarray | float:
    """Return a Python float for 0-d results, the array otherwise."""
    return float(value) if np.ndim(value) == 0 else value


def wind_pressure(speed: ArrayLike, air_density: ArrayLike) -> np.ndarray | float:
    """Dynamic wind pressure ``q = 0.5 * rho * v**2``.

    Parameters
    ----------
    speed : array_like
        Wind speed [m/s].
    air_density : array_like
        Air density [kg/m^3].

    Returns
    -------
    float or ndarray
        Pressure [Pa].
    """
    v = np.asarray(speed, dtype=float)
    return _out(0.5 * np.asarray(air_density, dtype=float) * (v * v))


def wind_force(
    relative_speed: ArrayLike,
    area: ArrayLike,
    drag_coefficient: ArrayLike,
    air_density: ArrayLike,
) -> np.ndarray | float:
    """Signed drag force along one axis, ``C * 0.5 * rho * A * u * |u|``.

    Parameters
    ----------
    relative_speed : array_like
        Relative wind component ``u`` along the axis, wind minus body velocity [m/s].
    area : array_like
        Area facing the wind along that axis [m^2].
    drag_coefficient : array_like
        Force coefficient [-].
    air_density : array_like
        Air density [kg/m^3].

    Returns
    -------
    float or ndarray
        Force [N], with the sign of ``u``; inputs broadcast.
    """
    u = np.asarray(relative_speed, dtype=float)
    # same operation order as C * wind_pressure(u, rho) * A, so steady wind matches it bit for bit
    q_signed = 0.5 * np.asarray(air_density, dtype=float) * (u * np.abs(u))
    drag = np.asarray(drag_coefficient, dtype=float)
    return _out(drag * q_signed * np.asarray(area, dtype=float))


def height_factor(height: ArrayLike, reference_height: float = 10.0) -> np.ndarray | float:
    """Pressure height factor ``K_h = [((h / h_ref)**0.14 + 0.4) / 1.4]**2`` (EN 13001-2 style).

    Parameters
    ----------
    height : array_like
        Height above ground [m], ``>= 0``.
    reference_height : float, optional
        Height at which the wind speed is given [m]; ``K_h = 1`` there.

    Returns
    -------
    float or ndarray
        Factor on the wind pressure [-].
    """
    h = np.asarray(height, dtype=float)
    if reference_height <= 0:
        raise ValueError(f"reference_height must be > 0, got {reference_height!r}")
    if np.any(h < 0) or not np.all(np.isfinite(h)):
        raise ValueError(f"height must be finite and >= 0, got {height!r}")
    return _out((((h / reference_height) ** 0.14 + 0.4) / 1.4) ** 2)


def speed_factor(
    profile: str, height: float, reference_height: float, exponent: float = 0.14
) -> float:
    """Wind speed at ``height`` over the scenario's speed at ``reference_height`` [-].

    Parameters
    ----------
    profile : {"none", "gbt3811", "power"}
        ``none``: the scenario's speed at every height (it is the speed at the crane);
        ``gbt3811``: the square root of the pressure factor :func:`height_factor`;
        ``power``: ``(h / h_ref)**exponent``.
    height, reference_height : float
        Heights above the ground rails [m].
    exponent : float, optional
        Power-law exponent (``power`` only).
    """
    if profile == "none":
        return 1.0
    if profile == "gbt3811":
        return float(np.sqrt(height_factor(height, reference_height)))
    if profile == "power":
        if reference_height <= 0 or height < 0:
            raise ValueError(f"heights must be >= 0 (reference > 0), got {height!r}")
        return float((height / reference_height) ** exponent)
    raise ValueError(f"height_profile must be 'none', 'gbt3811' or 'power', got {profile!r}")


def kaimal_spectrum(
    f: ArrayLike, sigma: float, mean_speed: float, height: float
) -> np.ndarray | float:
    """One-sided Kaimal spectrum of the longitudinal wind speed (IEC 61400-1).

    ``S(f) = (4 sigma^2 L / V) / (1 + 6 f L / V)**(5/3)`` with ``L = 8.1 * 0.7 * min(h, 60)``;
    it integrates to ``sigma**2`` over ``0..inf``.

    Parameters
    ----------
    f : array_like
        Frequency [Hz], ``>= 0``.
    sigma : float
        Standard deviation of the wind speed [m/s].
    mean_speed : float
        Mean wind speed [m/s], ``> 0``.
    height : float
        Height above ground [m], ``> 0``.

    Returns
    -------
    float or ndarray
        PSD [m^2/s^2/Hz].
    """
    if mean_speed <= 0 or height <= 0:
        raise ValueError(f"mean_speed and height must be > 0, got {mean_speed!r}, {height!r}")
    fr = np.asarray(f, dtype=float)
    t_l = 8.1 * 0.7 * min(height, 60.0) / mean_speed  # integral time scale L / V [s]
    return _out(4.0 * sigma**2 * t_l / (1.0 + 6.0 * fr * t_l) ** (5.0 / 3.0))


def davenport_spectrum(f: ArrayLike, sigma: float, mean_speed: float) -> np.ndarray | float:
    """One-sided Davenport spectrum, scaled to integrate to ``sigma**2``.

    Davenport: ``f S / (kappa U^2) = 4 x^2 / (1 + x^2)**(4/3)``, ``x = 1200 f / U``; its integral
    is ``6 kappa U^2``, so ``kappa U^2`` is replaced by ``sigma**2 / 6``.

    Parameters
    ----------
    f : array_like
        Frequency [Hz], ``>= 0``.
    sigma : float
        Standard deviation of the wind speed [m/s].
    mean_speed : float
        Mean wind speed ``U`` at 10 m [m/s], ``> 0``.

    Returns
    -------
    float or ndarray
        PSD [m^2/s^2/Hz].
    """
    if mean_speed <= 0:
        raise ValueError(f"mean_speed must be > 0, got {mean_speed!r}")
    scale = 1200.0 / mean_speed
    x = scale * np.asarray(f, dtype=float)
    # x^2 / f written as scale * x: finite at f = 0
    return _out((4.0 / 6.0) * sigma**2 * scale * x / (1.0 + x * x) ** (4.0 / 3.0))


def _check_time(time: np.ndarray) -> float:
    """Validate a uniform ascending 1-D grid; return its step (0.0 for fewer than 2 samples)."""
    if time.ndim != 1:
        raise ValueError(f"time must be 1-D, got shape {time.shape}")
    if not np.all(np.isfinite(time)):
        raise ValueError("time must be finite")
    if time.size < 2:
        return 0.0
    dt = (time[-1] - time[0]) / (time.size - 1)
    if dt <= 0:
        raise ValueError("time must be ascending")
    # rounding of np.arange / linspace grows with |t|, so allow a few ulps of the largest time
    tol = 1e-6 * dt + 16.0 * np.finfo(float).eps * max(abs(time[0]), abs(time[-1]))
    if np.max(np.abs(np.diff(time) - dt)) > tol:
        raise ValueError("time must be uniformly spaced")
    return float(dt)


def _unit_gaussian_process(
    shape_fn: Callable[[np.ndarray], np.ndarray],
    n: int,
    dt: float,
    f_max: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Spectral-representation sample of unit theoretical variance, ``n`` points at step ``dt``."""
    # pad beyond twice the record: the series' period 1/df then exceeds the record and the
    # low-frequency end of the spectrum is resolved
    m = max(_MIN_FFT_SIZE, 1 << (2 * n - 1).bit_length())
    df = 1.0 / (m * dt)
    f_cut = min(f_max, 0.5 / dt)
    # skip DC (zero mean) and the Nyquist bin, whose cosine loses its phase on the grid
    k = np.arange(1, m // 2)
    k = k[k * df <= f_cut]
    if k.size == 0:
        raise ValueError(
            f"no spectral line between {df:.3g} Hz and the cut-off {f_cut:.3g} Hz; "
            "raise f_max or the sampling rate"
        )
    power = np.asarray(shape_fn(k * df), dtype=float) * df  # S(f_k) df per line
    variance = float(np.sum(power))
    if not variance > 0:
        raise ValueError("the turbulence spectrum has no power below the cut-off")
    amplitude = np.sqrt(2.0 * power / variance)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=k.size)
    spectrum = np.zeros(m // 2 + 1, dtype=complex)
    # irfft divides by m and sums each line with its conjugate: m/2 turns A e^{i phi} into A cos
    spectrum[k] = 0.5 * m * amplitude * np.exp(1j * phase)
    return np.fft.irfft(spectrum, n=m)[:n]


def gust_series(
    model: str,
    time: np.ndarray,
    mean_speed: np.ndarray | float,
    intensity: float,
    seed: int,
    *,
    height: float = 30.0,
    paper_bandwidth: float = 1.0,
    f_max: float = 10.0,
) -> np.ndarray:
    """Instantaneous wind speed ``v(t) = V(t) * (1 + intensity * xi(t))`` on a uniform grid.

    ``xi`` is a zero-mean Gaussian process of unit theoretical variance (the variance of the
    discretised spectrum, not the sample one), built from cosines at the lines of an FFT grid up
    to ``min(f_max, Nyquist)`` with uniform random phases from ``np.random.default_rng(seed)``.
    The spectrum's shape uses ``V_ref = max(mean(V), 1.0)``. Negative speeds are not clipped.

    Parameters
    ----------
    model : {"none", "paper", "kaimal", "davenport"}
        ``"none"``: ``v = V``; ``"paper"``: flat spectrum on ``0..paper_bandwidth`` (the paper's
        eq. 11); ``"kaimal"``: Kaimal shape at ``height``; ``"davenport"``: Davenport shape.
    time : ndarray
        1-D, ascending, uniformly spaced times [s].
    mean_speed : float or ndarray
        Mean wind speed ``V``, scalar or the shape of ``time`` [m/s].
    intensity : float
        Turbulence intensity ``sigma / V`` [-], ``>= 0``.
    seed : int
        Seed of the phases; the same seed gives the same series.
    height : float, optional
        Height for the Kaimal length scale [m].
    paper_bandwidth : float, optional
        Upper frequency of the paper's band-limited noise [Hz]; assumed, the paper gives none.
    f_max : float, optional
        Highest frequency generated [Hz].

    Returns
    -------
    ndarray
        Wind speed [m/s], shape of ``time``.
    """
    if model not in TURBULENCE_MODELS:
        raise ValueError(
            f"unknown turbulence model {model!r}; valid models: {', '.join(TURBULENCE_MODELS)}"
        )
    if not (math.isfinite(intensity) and intensity >= 0):
        raise ValueError(f"intensity must be finite and >= 0, got {intensity!r}")
    t = np.asarray(time, dtype=float)
    dt = _check_time(t)
    v_mean = np.asarray(mean_speed, dtype=float)
    if v_mean.ndim != 0 and v_mean.shape != t.shape:
        raise ValueError(f"mean_speed must be scalar or of shape {t.shape}, got {v_mean.shape}")
    v_mean = np.array(np.broadcast_to(v_mean, t.shape), dtype=float)
    if model == "none" or intensity == 0 or t.size == 0:
        return v_mean
    if t.size < 2:
        raise ValueError("a turbulent series needs at least 2 time samples")
    if f_max <= 0:
        raise ValueError(f"f_max must be > 0, got {f_max!r}")

    v_ref = max(float(np.mean(v_mean)), 1.0)
    if model == "paper":
        if paper_bandwidth <= 0:
            raise ValueError(f"paper_bandwidth must be > 0, got {paper_bandwidth!r}")

        def shape(f: np.ndarray) -> np.ndarray:
            return (f <= paper_bandwidth).astype(float)

    elif model == "kaimal":

        def shape(f: np.ndarray) -> np.ndarray:
            return kaimal_spectrum(f, 1.0, v_ref, height)

    else:

        def shape(f: np.ndarray) -> np.ndarray:
            return davenport_spectrum(f, 1.0, v_ref)

    xi = _unit_gaussian_process(shape, t.size, dt, f_max, np.random.default_rng(seed))
    return v_mean * (1.0 + intensity * xi)


def beaufort_sigma(level: int) -> float:
    """The paper's turbulent wind-speed standard deviation for a Beaufort level.

    Linear from 0.2 m/s at level 5 to 4.0 m/s at level 12.

    Parameters
    ----------
    level : int
        Beaufort number, 5..12.

    Returns
    -------
    float
        Standard deviation [m/s].
    """
    n = operator.index(level)
    if not 5 <= n <= 12:
        raise ValueError(f"Beaufort level must be within 5..12, got {level!r}")
    return float(np.interp(n, (5.0, 12.0), (0.2, 4.0)))


def beaufort_level(speed: float) -> int:
    """Beaufort number of a 10-min mean wind speed at 10 m.

    Parameters
    ----------
    speed : float
        Mean wind speed [m/s], ``>= 0``.

    Returns
    -------
    int
        Beaufort number 0..12; a lower bound belongs to its level.
    """
    if not (math.isfinite(speed) and speed >= 0):
        raise ValueError(f"speed must be finite and >= 0, got {speed!r}")
    return int(np.searchsorted(_BEAUFORT_LOWER_BOUNDS, speed, side="right"))
