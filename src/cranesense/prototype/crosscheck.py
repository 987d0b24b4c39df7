"""Cross-checking the reduced-order model against the prototype: scenarios and agreement.

The agreement of two runs of one scenario is measured per channel as a root-mean-square
difference over the common time grid: wheel loads relative to each wheel's nominal load, the
lateral offset in metres, the swing angles in radians. Impact transients (a wheel leaving or
meeting its rail in either run, and :data:`TRANSIENT_WINDOW` around it) are left out of the
wheel-load figure and reported apart. The carriage scenarios are measured by their events:
the end buffer's force peak, its stroke and the impact speed (:func:`impact`), and the time a
braked carriage starts to slide (:func:`slide_onset`). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cranesense.physics.simulation import RunResult
from cranesense.prototype.liftoff import LOAD_FLOOR
from cranesense.spec import WHEELS, Scenario, load_scenario

TRANSIENT_WINDOW = 0.1
"""Time [s] either side of a wheel's contact change left out as an impact transient."""


SLIDE_SPEED = 0.01
"""A braked carriage faster than this has started to slide [m/s]."""


def carriage_scenarios() -> list[Scenario]:
    """The end-buffer impact and the storm slide.

    ``buffer-impact``: the trolley from 5 m, driven at full torque to its rated speed into the
    +6 m end buffer, the 20 t gate hoisted, no wind. ``storm-slide``: both carriages braked on
    a wet rail (``adhesion_factor`` 0.55), no clamps or pin, the wind along the rails ramped
    from 0 to 50 m/s in 12 s, past the 39 m/s at which the gantry's brakes let go.
    """
    hazard = load_scenario("paper-hazard")
    return [
        hazard.replace(
            name="buffer-impact",
            description="trolley driven at rated speed into its +6 m end buffer, 20 t gate",
            duration=6.0,
            trolley={"position0": 5.0, "torque": [[0.0, 0.0], [0.5, 9000.0], [6.0, 9000.0]]},
            wind={"mean_speed": 0.0, "turbulence": "none"},
        ),
        hazard.replace(
            name="storm-slide",
            description="braked on a wet rail, wind along the rails ramped 0-50 m/s: it slides",
            duration=12.0,
            trolley={"brake": True, "torque": [[0.0, 0.0]]},
            gantry={"brake": True},
            track={"adhesion_factor": 0.55},
            wind={
                "mean_speed": [[0.0, 0.0], [12.0, 50.0]],
                "direction": math.pi / 2.0,
                "turbulence": "none",
            },
        ),
    ]


@dataclass(frozen=True)
class Impact:
    """A carriage's first impact on an end buffer: peak force [N], stroke [m], speed [m/s]
    just before contact and contact time [s]; ``None`` where it never touches."""

    force: float
    stroke: float
    speed: float
    time: float


def impact(run: RunResult, carriage: str = "trolley") -> Impact | None:
    """The first buffer impact of ``carriage`` (``trolley`` or ``gantry``) in a run."""
    force = run[f"buffer_force_{carriage}"]
    touching = np.flatnonzero(force > 0.0)
    if touching.size == 0:
        return None
    first = int(touching[0])
    # the impact ends when the buffer lets go again
    gaps = np.flatnonzero(force[first:] <= 0.0)
    last = first + int(gaps[0]) if gaps.size else force.size
    speed = run[f"{carriage}_speed"][max(first - 1, 0)]
    return Impact(
        force=float(force[first:last].max()),
        stroke=float(run[f"buffer_stroke_{carriage}"][first:last].max()),
        speed=float(abs(speed)),
        time=float(run.time[first]),
    )


def slide_onset(run: RunResult, carriage: str = "gantry") -> float | None:
    """Time [s] a braked carriage first passes :data:`SLIDE_SPEED`; ``None``: it holds."""
    moving = np.flatnonzero(np.abs(run[f"{carriage}_speed"]) > SLIDE_SPEED)
    return float(run.time[moving[0]]) if moving.size else None


def crosscheck_scenarios() -> list[Scenario]:
    """The cross-check's scenarios: the built-in ``calm``, ``paper-hazard`` and
    ``storm-gust`` and three more (the carriage scenarios are :func:`carriage_scenarios`).

    ``paper-hazard-settled``: the paper's case with the rear-right rail support 5 mm down
    (the paper's settlement). ``crosswind``: the trolley driven with the 20 t gate while the
    wind rises to 25 m/s across the rails (Kaimal gusts, 15%): lateral offset and ``phi``.
    ``hoist-swing``: the gate released swinging in both planes while it is hoisted 0.7 m and
    the trolley travels in a light quartering wind.
    """
    hazard = load_scenario("paper-hazard")
    return [
        load_scenario("calm"),
        hazard,
        load_scenario("storm-gust"),
        hazard.replace(
            name="paper-hazard-settled",
            description="paper-hazard with the rear-right rail support settled by 5 mm",
            track={"settlement": {"RR": 0.005}},
        ),
        hazard.replace(
            name="crosswind",
            description="trolley driven with the 20 t gate, wind rising to 25 m/s across the rails",
            seed=4,
            trolley={"torque": [[0.0, 0.0], [2.0, 7500.0], [10.0, 7500.0]]},
            wind={
                "mean_speed": [[0.0, 10.0], [3.0, 25.0], [10.0, 25.0]],
                "direction": math.pi / 2.0,
                "turbulence": "kaimal",
                "intensity": 0.15,
            },
        ),
        hazard.replace(
            name="hoist-swing",
            description="gate swinging in both planes, hoisted 0.7 m while the trolley travels",
            seed=5,
            payload={"theta0": 0.1, "phi0": 0.05},
            trolley={"torque": [[0.0, 0.0], [2.0, 5000.0], [10.0, 5000.0]]},
            hoist={"speed": [[0.0, 0.0], [1.0, 0.0], [1.5, -0.1], [7.5, -0.1], [8.0, 0.0]]},
            wind={
                "mean_speed": 5.0,
                "direction": math.pi / 4.0,
                "turbulence": "davenport",
                "intensity": 0.1,
            },
        ),
    ]


@dataclass(frozen=True)
class Agreement:
    """How closely two runs of one scenario agree.

    Attributes
    ----------
    scenario
        Its name.
    wheel_load
        Per wheel, RMS difference outside impact transients relative to the nominal load [-].
    wheel_load_all
        The same over every sample [-].
    wheel_load_max
        Per wheel, largest difference relative to the nominal load, every sample [-].
    transient
        Fraction of the samples left out as impact transients [-].
    lateral_offset, theta, phi
        RMS differences [m], [rad], [rad].
    """

    scenario: str
    wheel_load: dict[str, float]
    wheel_load_all: dict[str, float]
    wheel_load_max: dict[str, float]
    transient: float
    lateral_offset: float
    theta: float
    phi: float


def transients(a: RunResult, b: RunResult, window: float = TRANSIENT_WINDOW) -> np.ndarray:
    """Samples within ``window`` of a wheel leaving or meeting its rail in either run."""
    t = a.time
    events = []
    for run in (a, b):
        for w in WHEELS:
            touching = run[f"wheel_load_{w}"] > LOAD_FLOOR
            events.append(t[1:][touching[1:] != touching[:-1]])
    times = np.concatenate(events)
    mask = np.zeros(t.size, dtype=bool)
    for event in times:
        mask |= np.abs(t - event) <= window
    return mask


def agreement(reduced: RunResult, prototype: RunResult) -> Agreement:
    """The agreement of a reduced-model run and a prototype run of one scenario."""
    if reduced.time.shape != prototype.time.shape or not np.allclose(reduced.time, prototype.time):
        raise ValueError("the two runs are not on the same time grid")
    skip = transients(reduced, prototype)
    keep = ~skip if (~skip).any() else np.ones_like(skip)
    rel, rel_all, rel_max = {}, {}, {}
    for w in WHEELS:
        name = f"wheel_load_{w}"
        diff = (prototype[name] - reduced[name]) / reduced.nominal_wheel_load[w]
        rel[w] = _rms(diff[keep])
        rel_all[w] = _rms(diff)
        rel_max[w] = float(np.max(np.abs(diff)))

    def channel(name: str) -> float:
        return _rms(prototype[name] - reduced[name])

    return Agreement(
        scenario=reduced.scenario.name,
        wheel_load=rel,
        wheel_load_all=rel_all,
        wheel_load_max=rel_max,
        transient=float(skip.mean()),
        lateral_offset=channel("lateral_offset"),
        theta=channel("theta"),
        phi=channel("phi"),
    )


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))
