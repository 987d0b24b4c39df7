"""Look-ahead advice: the largest drive torques and travel speed that keep the verdict SAFE.

For a set of current conditions, candidate operations x gust realizations are simulated with the
reduced model in one batch (:func:`cranesense.physics.simulation.simulate_batch`) over the
crane's look-ahead horizon. A run *holds* when every safety indicator stays inside its WARNING
limit at every sample (no criterion of :mod:`cranesense.safety` fires: wheel-load change below
``wheel_load_warning``, lateral offset and vertical lift within their limits). A candidate
holds when at least ``probability`` of its gust realizations hold, for both drive directions.

* trolley torque ``T``: from the current speed, the trolley drive ramps to ``+-T`` in
  ``torque_ramp`` and holds it; gantry braked; torque 0 from rest is the trolley parked on its
  brake;
* gantry torque ``G``: the same for the gantry drive, trolley parked (on its brake when at
  rest); torque 0 is the crane parked, both brakes on;
* speed ``v`` (the stop): the trolley starts at ``+-v`` and its drive brakes to rest at its
  largest deceleration, reached in ``torque_ramp``, then holds against the mean wind.

The advice is the largest candidate below which every candidate holds (the first failure ends
the search), refined by bisection where asked. SI units: m/s, N*m, kg, m, rad, s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cranesense.physics.simulation import (
    RunResult,
    nominal_wheel_loads_for,
    on_open_rails,
    simulate_batch,
)
from cranesense.physics.wind import speed_factor
from cranesense.spec import WHEELS, CraneSpec, SafetyLimits, parse_scenario

OUTPUT_RATE = 50.0
"""Samples per second the look-ahead checks [Hz]: above the wheels' ~20 Hz bounce."""


@dataclass(frozen=True)
class Conditions:
    """What the crane is in now.

    Parameters
    ----------
    wind_speed
        Mean wind speed [m/s].
    intensity
        Gust standard deviation / mean.
    direction
        Where the wind blows to, from +x [rad].
    payload_mass
        Hoisted gate [kg] (the lifting beam is added); 0 for the empty beam.
    rope_length
        [m].
    theta, phi
        Swing angles now [rad]; None: the steady deflection in the mean wind.
    trolley_speed
        [m/s].
    gate_area_x, gate_area_y
        The gate's windward areas [m^2]; None: the crane's gate.
    settlement
        Rail settlement per wheel [m], e.g. ``{"RR": 5e-4}``.
    """

    wind_speed: float
    intensity: float = 0.15
    direction: float = 0.0
    payload_mass: float = 0.0
    rope_length: float = 12.0
    theta: float | None = None
    phi: float | None = None
    trolley_speed: float = 0.0
    gate_area_x: float | None = None
    gate_area_y: float | None = None
    settlement: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class LookAheadAdvice:
    """The look-ahead's answer for one set of conditions.

    ``trolley``, ``gantry`` and ``speed`` list every candidate simulated as
    ``(value, share of realizations that held, lower of the two directions)``.
    """

    max_trolley_torque: float
    max_gantry_torque: float
    max_speed: float
    safe_at_rest: bool
    trolley: tuple[tuple[float, float], ...]
    gantry: tuple[tuple[float, float], ...]
    speed: tuple[tuple[float, float], ...]


JUDGED_LIMITS = ("wheel_load_warning", "lateral_offset_limit", "vertical_lift_tolerance")
"""The ``[safety]`` limits :func:`holds` judges a run by (and so an advice table's key)."""


def holds(run: RunResult, limits: SafetyLimits) -> bool:
    """True when no safety criterion fires at any sample of the run (the limits it reads are
    :data:`JUDGED_LIMITS`)."""
    n0 = np.array([run.nominal_wheel_load[w] for w in WHEELS])
    loads = run.wheel_loads()
    lat, lift = run["lateral_offset"], run["vertical_lift"]
    if not (np.all(np.isfinite(loads)) and np.all(np.isfinite(lat)) and np.all(np.isfinite(lift))):
        return False
    change = np.abs(loads - n0) / n0
    return bool(
        np.all(change < limits.wheel_load_warning)
        and np.all(loads > 0.0)
        and np.all(np.abs(lat) <= limits.lateral_offset_limit)
        and np.all(lift <= limits.vertical_lift_tolerance)
    )


class LookAhead:
    """Look-ahead simulation advisor for one crane.

    Parameters
    ----------
    crane
        The crane; its ``[advisory]`` group gives the horizon, probability, seeds, torque caps.
    torque_levels
        Candidate torques per drive, evenly from 0 to the drive's cap.
    speed_levels
        Candidate speeds, evenly up to the rated trolley speed (0 excluded).
    refine
        Bisection rounds after the coarse grid (each splits the bracket in four).
    seeds
        Gust realizations; default ``crane.advisory.seeds`` seeds from 0.
    """

    def __init__(
        self,
        crane: CraneSpec,
        torque_levels: int = 5,
        speed_levels: int = 3,
        refine: int = 0,
        seeds: Sequence[int] | None = None,
    ) -> None:
        if torque_levels < 2 or speed_levels < 1 or refine < 0:
            raise ValueError("need torque_levels >= 2, speed_levels >= 1, refine >= 0")
        self.crane = crane
        # the advice is about wind and drive, wherever on its rails the crane stands: the
        # candidates run on rails without ends (the verdict judges the end buffers)
        self._open_rails = on_open_rails(crane)
        self.settings = crane.advisory
        self.seeds = tuple(range(self.settings.seeds)) if seeds is None else tuple(seeds)
        if not self.seeds:
            raise ValueError("need at least one seed")
        self.trolley_torques = np.linspace(0.0, self.settings.trolley_torque_max, torque_levels)
        self.gantry_torques = np.linspace(0.0, self.settings.gantry_torque_max, torque_levels)
        top = crane.trolley.max_speed
        self.speeds = np.linspace(top / speed_levels, top, speed_levels)
        self.refine = refine

    # -- scenarios ------------------------------------------------------------------------

    def _base(self, c: Conditions, seed: int) -> dict:
        theta, phi = self.steady_swing(c)
        payload: dict = {
            "mass": c.payload_mass,
            "rope_length": c.rope_length,
            "theta0": theta if c.theta is None else c.theta,
            "phi0": phi if c.phi is None else c.phi,
        }
        if c.gate_area_x is not None:
            payload["area_x"] = c.gate_area_x
        if c.gate_area_y is not None:
            payload["area_y"] = c.gate_area_y
        return {
            "name": "lookahead",
            "duration": self.settings.horizon,
            "output_rate": OUTPUT_RATE,
            "seed": seed,
            "payload": payload,
            "trolley": {"speed0": c.trolley_speed},
            "gantry": {"brake": True},
            "wind": {
                "mean_speed": c.wind_speed,
                "direction": c.direction,
                "turbulence": self.settings.turbulence if c.intensity > 0 else "none",
                "intensity": c.intensity,
            },
            "track": {"settlement": dict(c.settlement)},
        }

    def _trolley_run(self, c: Conditions, torque: float, seed: int) -> dict:
        d = self._base(c, seed)
        if torque == 0.0 and c.trolley_speed == 0.0:
            d["trolley"]["brake"] = True  # not driving: parked on its brake
        else:
            d["trolley"]["torque"] = [[0.0, 0.0], [self.settings.torque_ramp, torque]]
        return d

    def _gantry_run(self, c: Conditions, torque: float, seed: int) -> dict:
        d = self._base(c, seed)
        d["trolley"]["brake"] = c.trolley_speed == 0.0
        if torque != 0.0:
            ramp = self.settings.torque_ramp
            d["gantry"] = {"brake": False, "torque": [[0.0, 0.0], [ramp, torque]]}
        return d

    def _speed_run(self, c: Conditions, speed: float, seed: int) -> dict:
        d = self._base(c, seed)
        d["trolley"] = {"speed0": speed, "torque": self.stop_profile(c, speed)}
        return d

    def stop_profile(self, c: Conditions, speed: float) -> list[list[float]]:
        """Braking torque from ``speed`` to rest: ramped at the drive's torque ramp, then hold.

        The deceleration rises to the drive's (adhesion-limited) maximum in ``torque_ramp``,
        stays there, and falls back as the trolley comes to rest (a triangle when the speed is
        too low to reach the maximum); afterwards the drive holds against the mean wind.
        """
        cap = self.settings.trolley_torque_max
        tau = self.settings.torque_ramp
        a_max = self.deceleration(c)
        full = -math.copysign(cap, speed)
        hold = self.holding_torque(c)
        v = abs(speed)
        if v >= a_max * tau:
            t_hold = v / a_max - tau
            return [[0.0, 0.0], [tau, full], [tau + t_hold, full], [2 * tau + t_hold, hold]]
        rise = math.sqrt(v * tau / a_max)
        return [[0.0, 0.0], [rise, full * rise / tau], [2 * rise, hold]]

    def deceleration(self, c: Conditions) -> float:
        """Largest braking deceleration of the trolley drive, adhesion-limited [m/s^2]."""
        cr = self.crane
        tr = cr.trolley
        hoisted = c.payload_mass + cr.hoist.lifting_beam_mass
        n0 = nominal_wheel_loads_for(cr, hoisted)
        grip = tr.adhesion * sum(n0[w] for w in tr.driven_wheels)
        force = min(self.settings.trolley_torque_max / tr.wheel_radius, grip)
        return force / (tr.mass + hoisted)

    def holding_torque(self, c: Conditions) -> float:
        """Drive torque that holds the trolley against the mean wind, within the cap [N*m].

        After an emergency stop the drive holds position; our model's brake cannot be set
        mid-run, so the drive balances the mean wind along the girder instead.
        """
        cr, ae = self.crane, self.crane.aerodynamics
        gate = c.payload_mass > 0.0
        ax = (c.gate_area_x if c.gate_area_x is not None else cr.gate.area_x) if gate else 0.0
        area = (
            ae.drag_coefficient_trolley * cr.trolley.windward_area_x
            + ae.drag_coefficient_gate * (ax + cr.hoist.lifting_beam_area_x)
        )
        v = c.wind_speed * self._wind_factor()
        cx = math.cos(c.direction)
        force = 0.5 * ae.air_density * area * v * v * cx * abs(cx)
        cap = self.settings.trolley_torque_max
        return float(np.clip(-force * cr.trolley.wheel_radius, -cap, cap))

    def steady_swing(self, c: Conditions) -> tuple[float, float]:
        """Swing angles at which the mean wind holds the load still [rad]."""
        cr = self.crane
        mass = c.payload_mass + cr.hoist.lifting_beam_mass
        gate = c.payload_mass > 0.0
        ax = (c.gate_area_x if c.gate_area_x is not None else cr.gate.area_x) if gate else 0.0
        ay = (c.gate_area_y if c.gate_area_y is not None else cr.gate.area_y) if gate else 0.0
        ax += cr.hoist.lifting_beam_area_x
        ay += cr.hoist.lifting_beam_area_y
        v = c.wind_speed * self._wind_factor()
        q = 0.5 * cr.aerodynamics.air_density * v * v * cr.aerodynamics.drag_coefficient_gate
        cx, sy = math.cos(c.direction), math.sin(c.direction)
        weight = mass * cr.environment.gravity
        return (
            math.atan2(q * ax * cx * abs(cx), weight),
            math.atan2(q * ay * sy * abs(sy), weight),
        )

    def _wind_factor(self) -> float:
        ae = self.crane.aerodynamics
        return speed_factor(
            ae.height_profile, self.crane.gantry.rail_height, ae.reference_height,
            ae.profile_exponent,
        )  # fmt: skip

    # -- running --------------------------------------------------------------------------

    def _fractions(self, runs: list[tuple[object, dict]]) -> dict[object, float]:
        """Share of held realizations per key, the lower of the two directions."""
        scenarios = [parse_scenario(d, source="look-ahead") for _, d in runs]
        results = simulate_batch(scenarios, self._open_rails, raise_on_failure=False)
        limits = self.crane.safety
        tally: dict[object, list[int]] = {}
        for (key, _), res in zip(runs, results, strict=True):
            tally.setdefault(key, []).append(int(holds(res, limits)))
        out: dict[object, float] = {}
        for (i, kind, value, _sign), ok in tally.items():  # type: ignore[misc]
            share = float(np.mean(ok))
            k = (i, kind, value)
            out[k] = min(out.get(k, 1.0), share)
        return out

    def _runs(self, jobs: Iterable[tuple[int, str, float]], conds: Sequence[Conditions]) -> list:
        make = {"trolley": self._trolley_run, "gantry": self._gantry_run, "speed": self._speed_run}
        runs = []
        for i, kind, value in jobs:
            for sign in (1.0, -1.0) if value else (1.0,):  # torque 0 has one direction
                for seed in self.seeds:
                    runs.append(((i, kind, value, sign), make[kind](conds[i], sign * value, seed)))
        return runs

    def advise(self, conditions: Conditions) -> LookAheadAdvice:
        """The advice for one set of conditions."""
        return self.advise_many([conditions])[0]

    def advise_many(self, conditions: Sequence[Conditions]) -> list[LookAheadAdvice]:
        """The advice for many sets of conditions, simulated together."""
        grids = {"trolley": self.trolley_torques, "gantry": self.gantry_torques}
        grids["speed"] = self.speeds
        jobs = [
            (i, k, float(v)) for i in range(len(conditions)) for k, g in grids.items() for v in g
        ]
        share = self._fractions(self._runs(jobs, conditions))
        p = self.settings.probability - 1e-9
        tried: dict[tuple[int, str], dict[float, float]] = {}
        for (i, kind, value), s in share.items():
            tried.setdefault((i, kind), {})[value] = s
        for _ in range(self.refine):
            jobs = []
            for key, seen in tried.items():
                low, high = _bracket(seen, p, 0.0 if key[1] == "speed" else None)
                if high is not None:
                    jobs += [(key[0], key[1], low + f * (high - low)) for f in (0.25, 0.5, 0.75)]
            if not jobs:
                break
            for (i, kind, value), s in self._fractions(self._runs(jobs, conditions)).items():
                tried[i, kind][value] = s
        out = []
        for i in range(len(conditions)):
            best = {}
            for kind in grids:
                floor = 0.0 if kind == "speed" else None
                best[kind] = _bracket(tried[i, kind], p, floor)[0]
            rest = tried[i, "trolley"].get(0.0, 0.0) >= p and tried[i, "gantry"].get(0.0, 0.0) >= p
            out.append(
                LookAheadAdvice(
                    max_trolley_torque=best["trolley"] if rest else 0.0,
                    max_gantry_torque=best["gantry"] if rest else 0.0,
                    max_speed=best["speed"] if rest else 0.0,
                    safe_at_rest=rest,
                    trolley=tuple(sorted(tried[i, "trolley"].items())),
                    gantry=tuple(sorted(tried[i, "gantry"].items())),
                    speed=tuple(sorted(tried[i, "speed"].items())),
                )
            )
        return out

    def held_share(
        self,
        conditions: Conditions,
        trolley_torque: float = 0.0,
        gantry_torque: float = 0.0,
        seeds: Sequence[int] | None = None,
    ) -> float:
        """Share of gust realizations that hold when driving with a given torque.

        Both directions are run; the lower share is returned. A nonzero ``gantry_torque``
        drives the gantry (trolley parked), else the trolley.
        """
        kind, value = ("gantry", gantry_torque) if gantry_torque else ("trolley", trolley_torque)
        ahead = self if seeds is None else LookAhead(self.crane, seeds=seeds)
        return ahead._fractions(ahead._runs([(0, kind, float(value))], [conditions]))[
            0, kind, float(value)
        ]


def _bracket(
    seen: Mapping[float, float], p: float, floor: float | None
) -> tuple[float, float | None]:
    """``(largest value below the first failure, first failure or None)``.

    ``floor`` is a value known to hold below the smallest candidate (speeds: 0, standing
    still); None where the smallest candidate is itself the floor (torque 0).
    """
    last = floor
    for value in sorted(seen):
        if seen[value] < p:
            return (0.0, None) if last is None else (last, value)
        last = value
    return (0.0 if last is None else last), None
