"""Designs of experiments: the paper's full factorial and a space-filling Latin hypercube.

A :class:`Design` is a table of points, one per run, with the columns of
:data:`~cranesense.doe.space.DESIGN_COLUMNS` in SI units. Every run gets its own turbulence
seed, drawn from the design's seed, so two runs never share a gust history.
"""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cranesense.doe.space import (
    DEFAULT_TROLLEY_POSITION,
    DESIGN_COLUMNS,
    FACTOR_NAMES,
    PAPER_FACTORS,
    PAPER_LOADS,
    PAPER_TORQUES,
    PAPER_WINDS,
    SEED,
    DesignError,
    Range,
    default_ranges,
    merge_ranges,
    paper_ranges,
)
from cranesense.spec import CraneSpec

DESIGNS: tuple[str, ...] = ("paper", "lhs")
"""Design names the ``doe`` command knows."""
PAPER_RUNS = len(PAPER_TORQUES) * len(PAPER_LOADS) * len(PAPER_WINDS)
SEED_LIMIT = 2**31
"""Per-run seeds are drawn from ``[0, SEED_LIMIT)``, distinct within a design."""
LHS_OPTIMIZATION = "random-cd"
"""scipy's centred-discrepancy swaps: better space filling, still one point per stratum."""


@dataclass(frozen=True)
class Design:
    """Points of a design of experiments.

    Attributes
    ----------
    name
        ``"paper"`` or ``"lhs"``.
    seed
        The seed the points and the per-run seeds come from.
    ranges
        Range of every factor (levels for the paper's factorial).
    points
        Column -> values, one per run; ``seed`` is int64, the rest float64 in SI units.
    options
        What else defines the design (levels, optimisation), JSON-able.
    """

    name: str
    seed: int
    ranges: dict[str, Range]
    points: dict[str, np.ndarray]
    options: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.points[SEED].size)

    def point(self, run: int) -> dict[str, float | int]:
        """Run ``run``'s factor values (``seed`` as int)."""
        return {
            c: int(self.points[c][run]) if c == SEED else float(self.points[c][run])
            for c in DESIGN_COLUMNS
        }

    def varying(self) -> list[str]:
        """The factors that take more than one value."""
        return [c for c in FACTOR_NAMES if np.unique(self.points[c]).size > 1]

    def to_json(self) -> dict[str, Any]:
        """Name, seed, runs, ranges and options (not the points)."""
        return {
            "name": self.name,
            "seed": self.seed,
            "runs": len(self),
            "ranges": {k: self.ranges[k].to_json() for k in FACTOR_NAMES if k in self.ranges},
            **self.options,
        }

    def digest(self) -> str:
        """SHA-256 of the points: two designs with equal digests run the same experiments."""
        h = hashlib.sha256()
        for c in DESIGN_COLUMNS:
            h.update(c.encode())
            h.update(np.ascontiguousarray(self.points[c]).tobytes())
        return h.hexdigest()


def run_seeds(n: int, seed: int) -> np.ndarray:
    """``n`` distinct turbulence seeds, from their own stream of ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    return rng.choice(SEED_LIMIT, size=n, replace=False).astype(np.int64)


def paper_design(seed: int = 0, ranges: Mapping[str, Range] | None = None) -> Design:
    """The paper's full factorial: 3 torques x 2 loads x 8 winds = 48 runs.

    Parameters
    ----------
    seed
        Seed of the per-run turbulence seeds.
    ranges
        Fixed values of ``wind_direction``, ``rope_length`` and ``trolley_position``
        (``low == high``); default :func:`~cranesense.doe.space.paper_ranges`.
    """
    fixed = paper_ranges() | dict(ranges or {})
    for name, rng in fixed.items():
        if name in PAPER_FACTORS:
            raise DesignError(f"the paper design sets {name} by its levels: it takes no --range")
        if not rng.fixed:
            raise DesignError(
                f"the paper design holds {name} at one value: give --range {name}=VALUE"
            )
    grid = np.array(list(itertools.product(PAPER_TORQUES, PAPER_LOADS, PAPER_WINDS)))
    n = grid.shape[0]
    points = {
        "trolley_torque": grid[:, 0].copy(),
        "payload_mass": grid[:, 1].copy(),
        "wind_speed": grid[:, 2].copy(),
        "wind_direction": np.full(n, fixed["wind_direction"].low),
        SEED: run_seeds(n, seed),
        "rope_length": np.full(n, fixed["rope_length"].low),
        "trolley_position": np.full(n, fixed["trolley_position"].low),
    }
    levels = {
        "trolley_torque": list(PAPER_TORQUES),
        "payload_mass": list(PAPER_LOADS),
        "wind_speed": list(PAPER_WINDS),
    }
    all_ranges = {
        "trolley_torque": Range(min(PAPER_TORQUES), max(PAPER_TORQUES)),
        "payload_mass": Range(min(PAPER_LOADS), max(PAPER_LOADS)),
        "wind_speed": Range(min(PAPER_WINDS), max(PAPER_WINDS)),
        **fixed,
    }
    return Design("paper", seed, all_ranges, points, {"levels": levels})


def lhs_design(runs: int, ranges: Mapping[str, Range], seed: int = 0) -> Design:
    """A Latin hypercube of ``runs`` points over the factors that vary in ``ranges``.

    Each varying factor's range is cut into ``runs`` equal strata and every stratum holds
    exactly one point; a factor with ``low == high`` is held there. The same seed gives the
    same design. ``ranges`` without ``trolley_position`` (written before it was a factor) hold
    the trolley's start at mid-span.
    """
    if runs < 1:
        raise DesignError(f"--runs {runs}: a design needs at least one run")
    if "trolley_position" not in ranges:
        mid = Range(DEFAULT_TROLLEY_POSITION, DEFAULT_TROLLEY_POSITION)
        ranges = {**ranges, "trolley_position": mid}
    missing = [k for k in FACTOR_NAMES if k not in ranges]
    if missing:
        raise DesignError(f"lhs design: no range for {', '.join(missing)}")
    varying = [k for k in FACTOR_NAMES if not ranges[k].fixed]
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0]))
    if varying:
        from scipy.stats import qmc  # slow to import: only when a hypercube is made

        sampler = qmc.LatinHypercube(
            d=len(varying), optimization=LHS_OPTIMIZATION if len(varying) > 1 else None, rng=rng
        )
        unit = sampler.random(runs)
    else:
        unit = np.zeros((runs, 0))
    points: dict[str, np.ndarray] = {}
    for name in FACTOR_NAMES:
        r = ranges[name]
        if name in varying:
            col = unit[:, varying.index(name)]
            points[name] = np.clip(r.low + col * (r.high - r.low), r.low, r.high)
        else:
            points[name] = np.full(runs, r.low)
    points[SEED] = run_seeds(runs, seed)
    points = {c: points[c] for c in DESIGN_COLUMNS}
    return Design(
        "lhs",
        seed,
        {k: ranges[k] for k in FACTOR_NAMES},
        points,
        {"optimization": LHS_OPTIMIZATION},
    )


def make_design(
    name: str,
    crane: CraneSpec,
    runs: int | None = None,
    seed: int = 0,
    ranges: Iterable[str] = (),
) -> Design:
    """A design by name, with ``--range`` texts applied over the defaults.

    ``runs`` is required for ``lhs``; for ``paper`` it may be omitted or must be 48.
    """
    if seed < 0:
        raise DesignError(f"--seed {seed}: a seed must be zero or positive")
    if runs is not None and runs < 1:
        raise DesignError(f"--runs {runs}: a design needs at least one run")
    if name == "paper":
        if runs is not None and runs != PAPER_RUNS:
            raise DesignError(f"--runs {runs}: the paper design has {PAPER_RUNS} runs")
        overrides = merge_ranges({}, ranges)
        return paper_design(seed, overrides)
    if name == "lhs":
        if runs is None:
            raise DesignError("the lhs design needs --runs N")
        return lhs_design(runs, merge_ranges(default_ranges(crane), ranges), seed)
    raise DesignError(f"unknown design {name!r} (one of {', '.join(DESIGNS)})")
