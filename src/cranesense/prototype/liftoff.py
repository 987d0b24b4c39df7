"""Telling a wheel that has lifted from one that was unloaded for an instant.

Contact dynamics unload a wheel for a few milliseconds at a time: an impact on the flanges, a
bounce after landing. A wheel has *lifted* when it carries no load for at least
:data:`LIFTOFF_TIME` (about three periods of the trolley's heave and pitch modes), or when a
gap opens between wheel and rail wider than :data:`LIFT_GAP`. Works on the runs of either
model. SI units.
"""

from __future__ import annotations

import numpy as np

from cranesense.physics.simulation import RunResult
from cranesense.spec import WHEELS

LIFTOFF_TIME = 0.05
"""Shortest time without load that counts as lifted [s]."""
LIFT_GAP = 1.0e-4
"""Gap between a wheel and its rail [m] that counts as lifted whatever its duration; a
loaded wheel is pressed about 1.6 mm into the rail (``rail_gap`` negative)."""
LOAD_FLOOR = 1.0
"""Wheel load [N] at or below which a wheel carries nothing."""


def lifted(
    result: RunResult, min_time: float = LIFTOFF_TIME, gap: float = LIFT_GAP
) -> dict[str, np.ndarray]:
    """Per wheel, the samples at which it has lifted (boolean arrays on the run's time grid).

    A run of samples without load counts whole once it lasts ``min_time`` [s] (from its first
    to its last unloaded sample plus one sample interval); any sample with a gap above
    ``gap`` [m] counts by itself.
    """
    t = result.time
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    out = {}
    for w in WHEELS:
        free = result[f"wheel_load_{w}"] <= LOAD_FLOOR
        mask = result[f"rail_gap_{w}"] > gap
        edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            if (stop - start) * step >= min_time - 1e-12:
                mask[start:stop] = True
        out[w] = mask
    return out


def liftoff_times(
    result: RunResult, min_time: float = LIFTOFF_TIME, gap: float = LIFT_GAP
) -> dict[str, float | None]:
    """Per wheel, the time it first lifted (see :func:`lifted`), or ``None``."""
    out: dict[str, float | None] = {}
    for w, mask in lifted(result, min_time, gap).items():
        out[w] = float(result.time[np.argmax(mask)]) if mask.any() else None
    return out
