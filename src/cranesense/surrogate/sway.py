"""The portal's sway responses: physics inputs that let the surrogate follow the corner loads.

The portal's girder sways in one lightly damped mode along each axis (the spec's
``sway_frequency_x/y`` and ``sway_damping_x/y``; 0.8 and 1.2 Hz at 2% for the preset). The
gusts ring those modes, and the sway moves several per cent of the corner loads' variance
(docs/validation.md): memory of some ten seconds that a recurrent network trained on one-second
chunks does not pick up from the wind alone. These columns are what the mode does with what
the network already sees: each mode as a filter

    H(s) = w^2 / (s^2 + 2 zeta w s + w^2)

driven by the horizontal loads on the girder that the inputs tell: the wind's drag along the
axis (``v^2 cos|cos|`` along ``x``, ``v^2 sin|sin|`` along ``y``, per unit of ``0.5 rho C A``),
the carriage's inertia (its measured speed through ``s H(s)``) and the rope's pull (hanging
mass times the swing angle). Discretised by the bilinear transform, prewarped at the mode's
frequency, at the model's sample rate; every run or crane starts at rest at its first sample
(the filter's steady state for that input), as the network's own state is primed.

SI units: Hz, s, m/s, kg, rad.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.signal import lfilter

SWAY_COLUMNS: tuple[str, ...] = (
    "sway_x(wind)",
    "sway_x(trolley)",
    "sway_x(rope)",
    "sway_y(wind)",
    "sway_y(gantry)",
    "sway_y(rope)",
)
"""Names of the network's sway input columns, after the encoded channels."""

SWAY_CHANNELS: tuple[str, ...] = (
    "wind_speed",
    "wind_direction",
    "trolley_speed",
    "gantry_speed",
    "payload_mass",
    "theta",
    "phi",
)
"""Input channels the sway columns are made from (all in paper Table 1)."""


@dataclass(frozen=True)
class PortalSway:
    """The portal's two sway modes and the hanging mass that is not in ``payload_mass``.

    Attributes
    ----------
    frequency_x, frequency_y : float
        First sway frequency across and along the rails [Hz].
    damping_x, damping_y : float
        Their damping ratios [-].
    beam_mass : float
        Lifting beam mass, hanging on the rope with the gate [kg].
    """

    frequency_x: float
    damping_x: float
    frequency_y: float
    damping_y: float
    beam_mass: float = 0.0

    def __post_init__(self) -> None:
        for name in ("frequency_x", "frequency_y"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("damping_x", "damping_y", "beam_mass"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be zero or more, got {getattr(self, name)}")

    @classmethod
    def from_manifest(cls, manifest: dict) -> PortalSway | None:
        """The modes of a dataset's crane (``manifest["crane_spec"]``); None without a portal."""
        spec = manifest.get("crane_spec") or {}
        g = spec.get("gantry") or {}
        keys = ("sway_frequency_x", "sway_damping_x", "sway_frequency_y", "sway_damping_y")
        if not all(isinstance(g.get(k), int | float) for k in keys):
            return None
        beam = (spec.get("hoist") or {}).get("lifting_beam_mass", 0.0)
        return cls(*(float(g[k]) for k in keys), beam_mass=float(beam or 0.0))

    def to_json(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> PortalSway:
        return cls(**{k: float(v) for k, v in data.items()})

    def coefficients(self, sample_rate: float) -> tuple[np.ndarray, np.ndarray]:
        """Biquad ``b (6, 3)`` and ``a (6, 3)`` (``a[:, 0] == 1``) of the six columns."""
        dt = 1.0 / float(sample_rate)
        bs, as_ = [], []
        modes = ((self.frequency_x, self.damping_x), (self.frequency_y, self.damping_y))
        for f, zeta in modes:
            w = 2.0 * math.pi * f
            k = w / math.tan(0.5 * w * dt)  # bilinear transform prewarped at the mode
            a0 = k * k + 2.0 * zeta * w * k + w * w
            a = np.array([a0, 2.0 * (w * w - k * k), k * k - 2.0 * zeta * w * k + w * w]) / a0
            force = w * w * np.array([1.0, 2.0, 1.0]) / a0  # H(s)
            rate = w * w * k * np.array([1.0, 0.0, -1.0]) / a0  # s H(s): from a speed
            for b in (force, rate, force):  # wind, carriage, rope
                bs.append(b)
                as_.append(a)
        return np.array(bs), np.array(as_)

    def drives(self, x: np.ndarray, features: tuple[str, ...]) -> np.ndarray:
        """Raw channels ``(..., len(features))`` -> the six filter inputs ``(..., 6)``."""
        col = {name: x[..., features.index(name)] for name in SWAY_CHANNELS}
        c, s = np.cos(col["wind_direction"]), np.sin(col["wind_direction"])
        v2 = col["wind_speed"] ** 2
        hanging = col["payload_mass"] + self.beam_mass
        return np.stack(
            [
                v2 * c * np.abs(c),
                col["trolley_speed"],
                hanging * col["theta"],
                v2 * s * np.abs(s),
                col["gantry_speed"],
                hanging * col["phi"],
            ],
            axis=-1,
        )


def missing_channels(features: tuple[str, ...]) -> list[str]:
    """The sway columns' channels that ``features`` lacks."""
    return [c for c in SWAY_CHANNELS if c not in features]


class SwayFilter:
    """The six sway columns for a run, or streaming for many rows (cranes), each with its state.

    Parameters
    ----------
    sway
        The portal's modes.
    features
        The model's input channels (they include :data:`SWAY_CHANNELS`).
    sample_rate
        The model's sample rate [Hz].
    """

    def __init__(self, sway: PortalSway, features: tuple[str, ...], sample_rate: float) -> None:
        missing = missing_channels(tuple(features))
        if missing:
            raise ValueError(f"the sway inputs need channel(s) {', '.join(missing)}")
        self.sway = sway
        self.features = tuple(features)
        self._b, self._a = sway.coefficients(sample_rate)
        b, a = self._b, self._a
        self._gain = b.sum(axis=1) / a.sum(axis=1)  # DC gain: 1 for a load, 0 for a speed
        self._state = np.zeros((0, len(SWAY_COLUMNS), 2))

    def _rest(self, u: np.ndarray) -> np.ndarray:
        """Transposed direct-form II state ``(..., 6, 2)`` at rest under constant input ``u``."""
        b, a = self._b, self._a
        y = self._gain * u
        z2 = b[:, 2] * u - a[:, 2] * y
        z1 = b[:, 1] * u - a[:, 1] * y + z2
        return np.stack([z1, z2], axis=-1)

    def run(self, x: np.ndarray) -> np.ndarray:
        """One run's raw channels ``(T, len(features))`` -> its sway columns ``(T, 6)``."""
        u = self.sway.drives(np.asarray(x, dtype=np.float64), self.features)
        if u.shape[0] == 0:
            return u
        zi = self._rest(u[0])
        return np.column_stack(
            [lfilter(self._b[j], self._a[j], u[:, j], zi=zi[j])[0] for j in range(u.shape[1])]
        )

    # ------------------------------------------------------------------ streaming, by row
    def grow(self, n: int) -> None:
        """Room for ``n`` rows (new rows start when first stepped with ``fresh``)."""
        if self._state.shape[0] < n:
            extra = np.zeros((n - self._state.shape[0], *self._state.shape[1:]))
            self._state = np.concatenate([self._state, extra])

    def step(self, rows: np.ndarray, x: np.ndarray, fresh: np.ndarray | None = None) -> np.ndarray:
        """Advance ``rows`` one sample: raw channels ``x (len(rows), k)`` -> ``(len(rows), 6)``.

        ``fresh`` (bool per row) starts those rows at rest under this sample first.
        """
        u = self.sway.drives(np.asarray(x, dtype=np.float64), self.features)
        z = self._state[rows]
        if fresh is not None and fresh.any():
            z[fresh] = self._rest(u[fresh])
        b, a = self._b, self._a
        y = b[:, 0] * u + z[..., 0]
        z1 = b[:, 1] * u - a[:, 1] * y + z[..., 1]
        z2 = b[:, 2] * u - a[:, 2] * y
        self._state[rows] = np.stack([z1, z2], axis=-1)
        return y
