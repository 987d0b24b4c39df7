"""Two-channel verification: the model against what is measured, and against the physics.

Measurable channel: each cycle, the mean signed relative residual of every measurable output
(the wheel heights the surrogate's loads imply, ``-N / k``, against the gap sensors; the lateral
offset against its sensor), folded into a window of ``length`` cycles with weights
``decay ** age``. The window error is the largest absolute weighted residual: zero-mean sensor
noise averages out, a persistent offset (drift) does not. :class:`ConsecutiveRule` fires when it
exceeds epsilon for ``n`` cycles in a row.

Non-measurable channel: the wheel loads are checked against the trolley's vertical force
balance, ``sum(N) = M_t g + T cos(theta) cos(phi)`` with the rope tension ``T`` from the load pin
(quasi-static: the trolley's heave acceleration is negligible), and against the measured heights
times the wheel stiffness. SI units: N, m, rad.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class WindowError:
    """Weighted mean of the last ``length`` cycle residuals, weights ``decay ** age``.

    Parameters
    ----------
    length
        Window length T [cycles].
    decay
        Weight ratio between consecutive cycles (0 < decay <= 1).
    """

    def __init__(self, length: int = 30, decay: float = 0.9) -> None:
        if length < 1 or not 0.0 < decay <= 1.0:
            raise ValueError(f"need length >= 1 and 0 < decay <= 1, got {length}, {decay}")
        self.length = length
        self.decay = decay
        self._cycles: deque[np.ndarray] = deque(maxlen=length)
        self._weights = decay ** np.arange(length)

    def push(self, residual: np.ndarray) -> float:
        """Add one cycle's mean residual per channel (NaN: no data); return the window error."""
        self._cycles.appendleft(np.asarray(residual, dtype=float))
        return self.value

    @property
    def value(self) -> float:
        if not self._cycles:
            return 0.0
        r = np.stack(self._cycles)
        w = self._weights[: r.shape[0], None] * np.isfinite(r)
        total = w.sum(axis=0)
        mean = np.where(
            total > 0, np.nansum(np.nan_to_num(r) * w, axis=0) / np.maximum(total, 1e-300), 0.0
        )
        # only the weight the window has seen so far counts: a fresh window is not diluted
        return float(np.max(np.abs(mean)))

    def clear(self) -> None:
        self._cycles.clear()


class ConsecutiveRule:
    """Fires when a value exceeds ``epsilon`` in ``n`` consecutive cycles."""

    def __init__(self, epsilon: float, n: int = 3) -> None:
        self.epsilon = epsilon
        self.n = n
        self.count = 0

    def push(self, error: float) -> bool:
        """One cycle's window error; True on the cycle the rule fires (and while it holds)."""
        self.count = self.count + 1 if error > self.epsilon else 0
        return self.count >= self.n

    def reset(self) -> None:
        self.count = 0


def force_balance(trolley_weight: float, tension: float, theta: float, phi: float) -> float:
    """The total vertical wheel load the trolley's weight and the rope demand [N]."""
    return trolley_weight + tension * math.cos(theta) * math.cos(phi)


def balance_residual(loads: np.ndarray, demand: float) -> float:
    """Relative violation of the vertical force balance, ``(sum(N) - demand) / demand``."""
    return float((np.sum(loads) - demand) / demand)


def project_on_balance(loads: np.ndarray, demand: float) -> np.ndarray:
    """The nearest loads (least squares) that satisfy the vertical force balance.

    Spreads the excess equally over the wheels on their rails (the force balance fixes the sum,
    not the distribution); a wheel off its rail stays at zero, and none goes below it.
    """
    out = np.maximum(np.asarray(loads, dtype=float), 0.0)
    for _ in range(out.size):
        on = out > 0.0
        if not on.any():
            return np.full(out.size, demand / out.size)
        out = np.where(on, out + (demand - float(out.sum())) / on.sum(), 0.0)
        if np.all(out >= 0.0):
            return out
        out = np.maximum(out, 0.0)
    return out
