"""Shape checks for the safety inputs: bad shapes raise, bad values are left for the criteria."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from cranesense.spec import WHEELS


def wheel_keys(mapping: Mapping[str, Any], name: str) -> None:
    """Raise ValueError unless `mapping` has exactly the keys in ``WHEELS``."""
    if not isinstance(mapping, Mapping):
        raise ValueError(f"{name} must map wheel names {list(WHEELS)} to values")
    missing = [w for w in WHEELS if w not in mapping]
    if missing:
        raise ValueError(f"{name} is missing wheel(s) {missing}; expected {list(WHEELS)}")
    unknown = [k for k in mapping if k not in WHEELS]
    if unknown:
        raise ValueError(f"{name} has unknown wheel(s) {unknown}; expected {list(WHEELS)}")


def scalar(value: Any, name: str) -> float:
    """`value` as a float; ValueError naming the channel if it is not one number."""
    arr = _as_float(value, name)
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a single number, got shape {arr.shape}")
    return float(arr)


def series(value: Any, name: str, n: int | None) -> np.ndarray:
    """`value` as a 1-D float array of length `n` (any length if None)."""
    arr = _as_float(value, name)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} samples but time has {n}")
    return arr


def nominal(nominal_wheel_load: Mapping[str, float]) -> np.ndarray:
    """Nominal wheel loads in ``WHEELS`` order, shape (4,)."""
    wheel_keys(nominal_wheel_load, "nominal_wheel_load")
    return np.array([scalar(nominal_wheel_load[w], f"nominal_wheel_load[{w}]") for w in WHEELS])


def _as_float(value: Any, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not numeric: {exc}") from None
