"""Input feature sets and output channels of the surrogate.

A feature set names dataset channels (docs/dataset.md). The network does not see angles raw:
``wind_direction`` enters as its cosine and sine, so 0 and 2 pi are the same wind.
"""

from __future__ import annotations

import functools

import numpy as np

OUTPUTS: tuple[str, ...] = (
    "wheel_load_FL",
    "wheel_load_FR",
    "wheel_load_RL",
    "wheel_load_RR",
    "lateral_offset",
    "vertical_lift",
)
"""The six safety outputs, in the network's output order (SI: N, N, N, N, m, m)."""

WHEEL_OUTPUTS: tuple[str, ...] = OUTPUTS[:4]
CORNER_OUTPUTS: tuple[str, ...] = (
    "gantry_load_A1",
    "gantry_load_A2",
    "gantry_load_B1",
    "gantry_load_B2",
)
"""The portal's four corner loads [N]: learnt after :data:`OUTPUTS` where a dataset has them."""
OUTPUT_SETS: dict[str, tuple[str, ...]] = {
    "trolley": OUTPUTS,
    "portal": (*OUTPUTS, *CORNER_OUTPUTS),
}
"""The output lists a model may have, by name; ``"auto"`` picks ``portal`` for a dataset with
the corner loads, else ``trolley``."""
EVENT_OUTPUTS: tuple[str, ...] = ("vertical_lift",)
"""Outputs that are zero most of the time: scored by RMSE and lift-off detection, not R^2."""
DEFAULT_LIFT_TOLERANCE = 5e-4
"""Vertical lift that counts as lift-off when the dataset's crane spec gives none [m]."""

TABLE1: tuple[str, ...] = (
    "wind_speed",
    "payload_mass",
    "trolley_torque",
    "gantry_torque",
    "hoist_torque",
    "hoist_speed",
    "trolley_speed",
    "gantry_speed",
    "theta",
    "phi",
    "rope_length",
    "wind_direction",
)
"""Paper Table 1's inputs (both swing angles, all three drive torques) plus the wind direction."""

FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "table1": TABLE1,
    # paper Table 4's "three input features": what the design of experiments varies
    "doe3": ("trolley_torque", "payload_mass", "wind_speed"),
    # Table 1 and the trolley's measured position (protocol channel ``trolley_x``, m from
    # mid-span): the corner loads shift with it by P e / span, which no Table 1 input tells
    "table1x": (*TABLE1, "trolley_x"),
}

ANGLES: frozenset[str] = frozenset({"wind_direction"})
"""Channels in radians that the network sees as (cos, sin)."""


def resolve_features(features: str | tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """A feature-set name or an explicit channel list -> the channel names.

    Raises
    ------
    ValueError
        For an unknown set name, an empty list or repeated channels.
    """
    if isinstance(features, str):
        if features not in FEATURE_SETS:
            raise ValueError(
                f"unknown feature set {features!r}; choose one of {', '.join(FEATURE_SETS)}"
            )
        return FEATURE_SETS[features]
    names = tuple(features)
    if not names or len(set(names)) != len(names):
        raise ValueError(f"a feature list needs distinct channel names, got {list(names)}")
    return names


def resolve_outputs(outputs: str, available: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """An output-set name -> the output channels, given the dataset's ``available`` channels.

    Raises
    ------
    ValueError
        For an unknown name, or ``"portal"`` on a dataset without the corner loads.
    """
    if outputs == "auto":
        return OUTPUT_SETS["portal" if set(CORNER_OUTPUTS) <= set(available) else "trolley"]
    if outputs not in OUTPUT_SETS:
        raise ValueError(
            f"unknown output set {outputs!r}; choose auto or one of {', '.join(OUTPUT_SETS)}"
        )
    return OUTPUT_SETS[outputs]


def encoded_names(features: tuple[str, ...]) -> tuple[str, ...]:
    """Names of the network's input columns for these channels."""
    out: list[str] = []
    for name in features:
        out += [f"cos({name})", f"sin({name})"] if name in ANGLES else [name]
    return tuple(out)


def encode(x: np.ndarray, features: tuple[str, ...]) -> np.ndarray:
    """Raw channel values ``(..., len(features))`` -> network inputs ``(..., n_encoded)``."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1] != len(features):
        raise ValueError(f"expected {len(features)} input channels, got {x.shape[-1]}")
    if not ANGLES.intersection(features):
        return x
    src, cos, sin = _encoding(tuple(features))
    out = x[..., src]
    out[..., cos] = np.cos(out[..., cos])
    out[..., sin] = np.sin(out[..., sin])
    return out


@functools.lru_cache(maxsize=64)
def _encoding(features: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source channel of each encoded column, and the columns that take a cosine, a sine."""
    src: list[int] = []
    cos: list[int] = []
    sin: list[int] = []
    for k, name in enumerate(features):
        if name in ANGLES:
            cos.append(len(src))
            sin.append(len(src) + 1)
            src += [k, k]
        else:
            src.append(k)
    return np.array(src), np.array(cos), np.array(sin)
