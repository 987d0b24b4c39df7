"""Tolerances for comparing results computed in float32 (the surrogate networks).

A float32 matrix product need not round the same way on two CPUs, nor for one row of a batch
as for the same row alone: OpenBLAS, oneDNN and ONNX Runtime pick their kernels per CPU and per
batch shape. Results are compared with an absolute tolerance of a few dozen float32 units in the
last place of the largest value compared, never bit for bit and never relative alone, since
some outputs (offsets, lifts) sit near zero.
"""

from __future__ import annotations

import numpy as np

EPS32 = float(np.finfo(np.float32).eps)


def float32_atol(reference: np.ndarray, ulps: float = 64.0) -> float:
    """``ulps * eps32 * max|reference|``: rounding of float32 work at the values' scale."""
    scale = float(np.max(np.abs(np.asarray(reference, dtype=float))))
    return ulps * EPS32 * max(scale, np.finfo(np.float32).tiny)


def assert_float32_close(actual, desired, ulps: float = 64.0, err_msg: str = "") -> None:
    """``actual`` equals ``desired`` up to float32 rounding at the scale of ``desired``."""
    np.testing.assert_allclose(
        actual, desired, rtol=0, atol=float32_atol(desired, ulps), err_msg=err_msg
    )


EPS64 = float(np.finfo(np.float64).eps)


def float64_atol(reference: np.ndarray, ulps: float = 1e4) -> float:
    """``ulps * eps64 * max|reference|``: rounding of float64 work (summation order, fused
    multiply-adds) at the values' scale, carried through a contracting filter."""
    scale = float(np.max(np.abs(np.asarray(reference, dtype=float))))
    return ulps * EPS64 * max(scale, np.finfo(np.float64).tiny)
