"""The precomputed advice table: the look-ahead's answers on a grid of conditions.

The real-time path reads this table instead of simulating: one look-ahead costs about a second
of CPU (some 200 runs of 10 s), while the service needs advice for 50 cranes every second
within a fifth of a core. The table is the look-ahead (:mod:`cranesense.advisory.lookahead`) run
on a grid of mean wind x gust intensity x wind direction x hoisted gate, made monotone (more
wind or more gusts never allow more), and read conservatively: between nodes the worst corner
of the cell counts, gustier winds than the grid are read at the top intensity with the same
peak gust, and beyond the grid's wind there is no answer. A gate larger than the crane's
is read at the equivalent wind ``v sqrt(A / A_ref)`` that gives the same force on it.
SI units: m/s, N*m, kg, rad.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from cranesense.advisory.lookahead import JUDGED_LIMITS, Conditions, LookAhead
from cranesense.spec import CraneSpec

WIND_SPEEDS = tuple(float(v) for v in range(0, 45, 5))
INTENSITIES = (0.1, 0.2, 0.3)
DIRECTIONS_DEG = (0.0, 45.0, 90.0, 135.0, 180.0)
"""Default grid; directions cover a half circle on a left-right symmetric trolley."""
PEAK_FACTOR = 3.0
"""Peak gust over the horizon as mean x (1 + PEAK_FACTOR x intensity), for gusts off the grid."""
_FIELDS = ("trolley_torque", "gantry_torque", "speed", "safe_at_rest")


@dataclass(frozen=True)
class Lookup:
    """What the table says for one set of conditions (None beyond the grid)."""

    max_trolley_torque: float
    max_gantry_torque: float
    max_speed: float
    safe_at_rest: bool
    beyond: str | None = None


@dataclass(frozen=True)
class AdviceTable:
    """Look-ahead advice on a grid, ``value[wind, intensity, direction, mass]``.

    ``key`` is the :func:`table_key` of the crane it was built for.
    """

    wind_speeds: np.ndarray
    intensities: np.ndarray
    directions: np.ndarray
    payload_masses: np.ndarray
    trolley_torque: np.ndarray
    gantry_torque: np.ndarray
    speed: np.ndarray
    safe_at_rest: np.ndarray
    key: str
    mirrored: bool
    seeds: int

    def lookup(
        self,
        wind_speed: float,
        intensity: float,
        direction: float,
        payload_mass: float,
        area_ratio: float = 1.0,
    ) -> Lookup:
        """The worst corner of the grid cell holding these conditions.

        Parameters
        ----------
        wind_speed, intensity, direction, payload_mass
            Mean wind [m/s], gusts (std / mean), wind direction [rad], hoisted gate [kg].
        area_ratio
            The gate's wind area over the crane's; above 1 the wind is read higher.
        """
        v = abs(wind_speed) * math.sqrt(max(area_ratio, 1.0))
        if not (math.isfinite(v) and math.isfinite(intensity) and math.isfinite(direction)):
            return Lookup(0.0, 0.0, 0.0, False, "non-finite conditions")
        top = float(self.intensities[-1])
        if intensity > top:
            # gustier than the grid: read it at the top intensity with the same peak gust
            v *= (1.0 + PEAK_FACTOR * intensity) / (1.0 + PEAK_FACTOR * top)
            intensity = top
        if v > self.wind_speeds[-1]:
            return Lookup(0.0, 0.0, 0.0, False, f"wind {v:.1f} m/s beyond the advice table")
        m = min(max(payload_mass, 0.0), float(self.payload_masses[-1]))
        iw = int(np.searchsorted(self.wind_speeds, v, side="left"))
        ii = int(np.searchsorted(self.intensities, max(intensity, 0.0), side="left"))
        jd = _direction_cell(self.directions, _fold(direction, self.mirrored), self.mirrored)
        jm = _bracket(self.payload_masses, m)
        cell = np.ix_([iw], [ii], jd, jm)
        return Lookup(
            float(self.trolley_torque[cell].min()),
            float(self.gantry_torque[cell].min()),
            float(self.speed[cell].min()),
            bool(self.safe_at_rest[cell].all()),
        )

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"key": self.key, "mirrored": self.mirrored, "seeds": self.seeds}
        with open(path, "wb") as fh:
            np.savez_compressed(
                fh,
                wind_speeds=self.wind_speeds,
                intensities=self.intensities,
                directions=self.directions,
                payload_masses=self.payload_masses,
                **{f: getattr(self, f) for f in _FIELDS},
                meta=np.array(json.dumps(meta)),
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> AdviceTable:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in z.files if k != "meta"}
        return cls(**arrays, **meta)


LOOKAHEAD_SETTINGS = (
    "horizon",
    "probability",
    "seeds",
    "trolley_torque_max",
    "gantry_torque_max",
    "torque_ramp",
    "turbulence",
)
"""The ``[advisory]`` values a table depends on (the alarm thresholds do not enter it)."""


def table_key(crane: CraneSpec) -> str:
    """SHA-256 of what a table's numbers depend on: the physics, the limits the look-ahead
    judges its runs by (:data:`~cranesense.advisory.lookahead.JUDGED_LIMITS`) and the
    look-ahead settings. Other limits (the portal's, the storm's) do not enter the table, so
    changing them keeps it valid."""
    settings = {k: getattr(crane.advisory, k) for k in LOOKAHEAD_SETTINGS}
    limits = {k: getattr(crane.safety, k) for k in JUDGED_LIMITS}
    text = json.dumps([crane.spec_hash(), limits, settings], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def mirrored(crane: CraneSpec) -> bool:
    """True when the trolley is left-right symmetric: wind from -a acts as from +a mirrored."""
    tr = crane.trolley
    mirror = {"FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL"}
    driven = set(tr.driven_wheels)
    return (
        tr.cm_offset_y == 0.0
        and tr.sheave_offset_y == 0.0
        and {mirror[w] for w in driven} == driven
    )


def build_table(
    crane: CraneSpec,
    wind_speeds: Sequence[float] = WIND_SPEEDS,
    intensities: Sequence[float] = INTENSITIES,
    directions_deg: Sequence[float] | None = None,
    payload_masses: Sequence[float] | None = None,
    lookahead: LookAhead | None = None,
    progress: Callable[[float], None] | None = None,
) -> AdviceTable:
    """Run the look-ahead on the grid (one batch per wind speed) and make it monotone."""
    ahead = lookahead if lookahead is not None else LookAhead(crane)
    mirror = mirrored(crane)
    if directions_deg is None:
        directions_deg = DIRECTIONS_DEG if mirror else tuple(range(0, 360, 45))
    masses = (0.0, crane.gate.rated_mass) if payload_masses is None else tuple(payload_masses)
    w = np.asarray(wind_speeds, float)
    i = np.asarray(intensities, float)
    d = np.radians(np.asarray(directions_deg, float))
    m = np.asarray(masses, float)
    shape = (w.size, i.size, d.size, m.size)
    out = {f: np.zeros(shape, dtype=bool if f == "safe_at_rest" else float) for f in _FIELDS}
    for a, v in enumerate(w):
        conds = [
            Conditions(float(v), float(ii), float(dd), float(mm), theta=None)
            for ii in i
            for dd in d
            for mm in m
        ]
        for k, adv in enumerate(ahead.advise_many(conds)):
            b, c, e = np.unravel_index(k, shape[1:])
            out["trolley_torque"][a, b, c, e] = adv.max_trolley_torque
            out["gantry_torque"][a, b, c, e] = adv.max_gantry_torque
            out["speed"][a, b, c, e] = adv.max_speed
            out["safe_at_rest"][a, b, c, e] = adv.safe_at_rest
        if progress is not None:
            progress((a + 1) / w.size)
    for f in _FIELDS:
        # more wind or stronger gusts never allow more, whatever one realization did
        acc = np.logical_and.accumulate if f == "safe_at_rest" else np.minimum.accumulate
        out[f] = acc(acc(out[f], axis=0), axis=1)
    return AdviceTable(
        w, i, d, m, **out, key=table_key(crane), mirrored=mirror, seeds=len(ahead.seeds)
    )


def shipped_table(crane: CraneSpec) -> AdviceTable | None:
    """The table that comes with the package for this crane, if its values match."""
    ref = resources.files("cranesense.advisory") / "tables" / f"{crane.name}.npz"
    if not ref.is_file():
        return None
    with resources.as_file(ref) as p:
        table = AdviceTable.load(p)
    return table if table.key == table_key(crane) else None


def table_for(crane: CraneSpec, cache: str | Path | None = None) -> AdviceTable:
    """The shipped table, else one cached under ``cache``, else build (minutes) and cache it."""
    table = shipped_table(crane)
    if table is not None:
        return table
    path = None if cache is None else Path(cache) / f"advice-{table_key(crane)[:16]}.npz"
    if path is not None and path.exists():
        return AdviceTable.load(path)
    table = build_table(crane)
    if path is not None:
        table.save(path)
    return table


def _fold(direction: float, mirror: bool) -> float:
    deg = math.degrees(direction) % 360.0
    return 360.0 - deg if mirror and deg > 180.0 else deg


def _bracket(nodes: np.ndarray, x: float) -> list[int]:
    """Indices of the grid nodes on either side of ``x`` (one on a node or past an end)."""
    hi = int(np.searchsorted(nodes, x, side="left"))
    if hi < nodes.size and math.isclose(float(nodes[hi]), x, rel_tol=1e-9, abs_tol=1e-9):
        return [hi]
    if hi == 0:
        return [0]
    if hi >= nodes.size:
        return [nodes.size - 1]
    return [hi - 1, hi]


def _direction_cell(nodes_rad: np.ndarray, deg: float, mirror: bool) -> list[int]:
    nodes = np.degrees(nodes_rad)
    if not mirror and deg > nodes[-1]:
        return [nodes.size - 1, 0]  # full circle: past the last node wraps to the first
    return _bracket(nodes, deg)
