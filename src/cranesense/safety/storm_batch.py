"""The storm criteria for many cranes at once, for the real-time service.

What the service can judge from what a crane sends, beside the Table 3 criteria of
:func:`cranesense.safety.batch.assess_batch`, with the closed forms of
:mod:`cranesense.safety.storm` (tests hold the two together):

* ``runaway``: a carriage faster than ``moving_speed`` with its brake applied, or faster than
  ``(1 + runaway_overspeed)`` times its rated speed (the drive encoders' speed);
* ``brake_margin``: holding force over the wind force along the rails, from the measured wind,
  hoisted mass, estimated wheel loads and the brake, clamp and pin states;
* ``wind_limit``: working while the gust (running mean of the measured wind over
  ``gust_window``) exceeds the load-dependent in-service limits, or while the advisor
  recommends stopping;
* ``buffer_impact``: a carriage reaching its travel range's end faster than its buffer's rated
  speed, or beyond the end by more than the buffer's stroke;
* measured evidence: a rail gap beyond ``rail_gap_tolerance`` is ``lift_off`` whatever the
  estimate says, and an estimate that disagrees with a direct measurement for
  ``disagreement_cycles`` consecutive model steps is ``model_disagrees``.

A channel a crane does not send (NaN here) skips the criteria that need it; a clamp or pin
state that is not sent counts as not engaged (no holding force is assumed that nobody
reported). SI units: m, s, m/s, rad, kg, N.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from cranesense.safety import storm
from cranesense.safety.verdict import Verdict
from cranesense.spec import WHEELS, CraneSpec

STORM_CRITERIA: tuple[str, ...] = (
    "runaway",
    "brake_margin",
    "buffer_impact",
    "wind_limit",
    "model_disagrees",
)
"""Criteria this module adds (``lift_off`` from a rail gap is Table 3's own)."""

STATE_CHANNELS: tuple[str, ...] = ("trolley_brake", "gantry_brake", "rail_clamps", "storm_pin")
"""Brake, clamp and pin states: 1 applied (engaged), 0 released."""

GAP_CHANNELS: tuple[str, ...] = tuple(f"rail_gap_{w}" for w in WHEELS)
LOAD_CELL_CHANNELS: tuple[str, ...] = tuple(f"load_cell_{w}" for w in WHEELS)
"""Measured wheel loads [N], where a crane has load cells (no protocol channel yet)."""

CHANNELS: tuple[str, ...] = (
    "wind_speed",
    "wind_direction",
    "trolley_torque",
    "gantry_torque",
    "hoist_speed",
    "trolley_speed",
    "gantry_speed",
    "trolley_x",
    "gantry_y",
    *STATE_CHANNELS,
    *GAP_CHANNELS,
    *LOAD_CELL_CHANNELS,
)
"""The sensor channels the storm criteria read."""

INDICATORS: tuple[str, ...] = ("brake_margin_trolley", "brake_margin_gantry", "gust")
"""Values each judgement reports where it could work them out (``inf``: no wind)."""


class StormResult(NamedTuple):
    """One crane's storm judgement."""

    verdict: Verdict
    criteria: tuple[str, ...]
    messages: list[str]
    indicators: dict[str, float]
    """``brake_margin_trolley``, ``brake_margin_gantry`` (``inf`` without wind), ``gust``,
    ``gust_pre_alarm``, ``gust_alarm`` [m/s]: those that could be worked out."""
    runaway: tuple[tuple[str, float], ...] = ()
    """(carriage, speed [m/s]) of each carriage running away."""


class _Constants:
    """What the criteria need of a crane, worked out once."""

    def __init__(self, crane: CraneSpec) -> None:
        self.crane = crane
        tr, ga = crane.trolley, crane.gantry
        beam = crane.hoist.lifting_beam_mass
        loaded = beam + crane.gate.rated_mass
        self.beam = beam
        self.gate_threshold = beam + 0.05 * crane.gate.rated_mass
        # sum(C A) along each carriage's rails, without and with a gate on the beam
        self.area = {
            c: (storm.drag_area(crane, c, beam), storm.drag_area(crane, c, loaded))
            for c in storm.CARRIAGES
        }
        self.half_rho = 0.5 * crane.aerodynamics.air_density
        self.braked_wheels = np.array([w in tr.brakes for w in WHEELS], dtype=float)
        self.driven_wheels = np.array([w in tr.driven_wheels for w in WHEELS], dtype=float)
        self.gantry_mass = ga.mass + tr.mass
        self.area_bare = np.array([self.area[k][0] for k in storm.CARRIAGES])
        self.area_loaded = np.array([self.area[k][1] for k in storm.CARRIAGES])
        self.rated = np.array([tr.max_speed, ga.max_speed])
        # travel ends and buffers; a carriage without them never fires buffer_impact
        ends = [(tr.travel_range, tr.buffer), (ga.travel_range, ga.buffer)]
        bounded = [t is not None and b is not None for t, b in ends]
        self.low = np.array(
            [t[0] if ok else -np.inf for (t, _), ok in zip(ends, bounded, strict=True)]
        )
        self.high = np.array(
            [t[1] if ok else np.inf for (t, _), ok in zip(ends, bounded, strict=True)]
        )
        self.stroke = np.array(
            [b.stroke if ok else np.inf for (_, b), ok in zip(ends, bounded, strict=True)]
        )
        self.buffer_speed = np.array(
            [b.rated_speed if ok else np.inf for (_, b), ok in zip(ends, bounded, strict=True)]
        )
        self.limits: dict[float, tuple[float, float]] = {}
        self._params: tuple[tuple[float, float], np.ndarray] | None = None

    def params(self, adhesion_factor: float, horizon: float) -> np.ndarray:
        """The kernel's parameters (see the ``_P_*`` indices)."""
        key = (adhesion_factor, horizon)
        if self._params is None or self._params[0] != key:
            crane, lim = self.crane, self.crane.safety
            tr, ga = crane.trolley, crane.gantry
            head = [
                self.half_rho,
                self.gate_threshold,
                tr.adhesion * adhesion_factor,
                ga.adhesion * adhesion_factor,
                ga.brakes,
                ga.driven_fraction,
                self.gantry_mass,
                crane.environment.gravity,
                ga.clamp_count * ga.clamp_force,
                ga.storm_pin_force,
                lim.brake_margin_warning,
                lim.brake_margin_alarm,
                1.0 + lim.runaway_overspeed,
                lim.moving_speed,
                lim.rail_gap_tolerance,
                float(lim.disagreement_cycles),
                horizon,
            ]
            pairs = [
                self.area_bare, self.area_loaded, self.rated, self.low, self.high, self.stroke,
                self.buffer_speed,
            ]  # fmt: skip
            p = np.array(head + [v for pair in pairs for v in pair.tolist()], dtype=np.float64)
            assert p.size == _N_PARAMS
            self._params = (key, p)
        return self._params[1]

    def wind_limits(self, mass: float) -> tuple[float, float]:
        if not math.isfinite(mass):
            return (math.nan, math.nan)
        held = self.limits.get(mass)
        if held is None:
            held = self.limits[mass] = storm.wind_limits(self.crane, mass)
        return held


_CONSTANTS: dict[int, _Constants] = {}


def _constants(crane: CraneSpec) -> _Constants:
    key = id(crane)
    held = _CONSTANTS.get(key)
    if held is None or held.crane is not crane:
        held = _CONSTANTS[key] = _Constants(crane)
    return held


_COL = {name: k for k, name in enumerate(CHANNELS)}
_T, _G = 0, 1  # carriage columns of the (crane, carriage) arrays: trolley, gantry
_SPEED = [_COL["trolley_speed"], _COL["gantry_speed"]]
_BRAKE = [_COL["trolley_brake"], _COL["gantry_brake"]]
_POSITION = [_COL["trolley_x"], _COL["gantry_y"]]
_GAPS = [_COL[g] for g in GAP_CHANNELS]
_CELLS = [_COL[g] for g in LOAD_CELL_CHANNELS]
_WORKING = [_COL["trolley_torque"], _COL["gantry_torque"], _COL["hoist_speed"]]
_C_WIND, _C_DIR = _COL["wind_speed"], _COL["wind_direction"]
_C_BRAKE0, _C_SPEED0, _C_POS0, _C_GAP0 = _BRAKE[0], _SPEED[0], _POSITION[0], _GAPS[0]
_C_CLAMPS, _C_PIN = _COL["rail_clamps"], _COL["storm_pin"]
_C_TT, _C_GT, _C_HS = _WORKING


_NANS = (math.nan,) * len(CHANNELS)


def channel_matrix(values: Sequence[Mapping[str, float]]) -> np.ndarray:
    """The held channels of each crane as one ``(n, len(CHANNELS))`` array, NaN where not sent."""
    # map() over the bound get runs in C: this is judged for every crane at every model step
    return np.array([list(map(v.get, CHANNELS, _NANS)) for v in values], dtype=float).reshape(
        len(values), len(CHANNELS)
    )


def _matrix(channels: Mapping[str, np.ndarray] | np.ndarray, n: int) -> np.ndarray:
    if isinstance(channels, np.ndarray):
        return channels
    x = np.full((n, len(CHANNELS)), np.nan)
    for name, v in channels.items():
        if name in _COL:
            x[:, _COL[name]] = v
    return x


# bits of a crane's flags (per carriage: the trolley's bit, the gantry's the next one up)
_LIFT = 1 << 0  # four bits, WHEELS order
_OVERSPEED = 1 << 4
_BRAKED_MOVING = 1 << 6
_IMPACT = 1 << 8
_EXHAUSTED = 1 << 10
_MARGIN_DANGER = 1 << 12
_MARGIN_WARN = 1 << 14
_KNOWN_T, _KNOWN_G = 1 << 16, 1 << 17
_WIND_DANGER = 1 << 18
_WIND_WARN = 1 << 19
_STOP = 1 << 20
_DISAGREES = 1 << 21
_GUST_KNOWN = 1 << 22
_DANGER = 1 << 23
_FIRED = 1 << 24
# any of a criterion's bits (per wheel, per carriage): most fired rows skip the other loops
_ANY_LIFT = 0b1111 * _LIFT
_ANY_RUNAWAY = 0b11 * (_OVERSPEED | _BRAKED_MOVING)
_ANY_END = 0b11 * (_IMPACT | _EXHAUSTED)
_ANY_MARGIN = 0b11 * (_MARGIN_DANGER | _MARGIN_WARN)
# the kernel's parameters, in the order of _Constants.params
(
    _P_HALF_RHO,
    _P_GATE,
    _P_ADH_T,
    _P_ADH_G,
    _P_SHARE_B,
    _P_SHARE_D,
    _P_GANTRY_W,
    _P_G,
    _P_CLAMP,
    _P_PIN,
    _P_WARN,
    _P_ALARM,
    _P_OVER,
    _P_MOVING,
    _P_GAP,
    _P_CYCLES,
    _P_HORIZON,
) = range(17)
_P_AREA_BARE, _P_AREA_LOADED, _P_RATED, _P_LOW, _P_HIGH, _P_STROKE, _P_BUFFER = (
    17,
    19,
    21,
    23,
    25,
    27,
    29,
)  # two each: trolley, gantry
_N_PARAMS = 31


@njit(cache=True)
def _kernel(x, loads, mass, gust, limits, cycles, stop, p, braked_w, driven_w, flags, margin,
            hold, force):  # fmt: skip
    # one pass per crane: a batch is tens of cranes, where numpy's per-call cost would rule
    for i in range(x.shape[0]):
        f = 0
        w, d, m = x[i, _C_WIND], x[i, _C_DIR], mass[i]
        q = p[_P_HALF_RHO] * w * abs(w)
        gate = 1 if m > p[_P_GATE] else 0
        area_at = _P_AREA_LOADED if gate else _P_AREA_BARE
        loads_ok = True
        on_b = 0.0
        on_d = 0.0
        for j in range(4):
            n_j = loads[i, j]
            if not np.isfinite(n_j):
                loads_ok = False
            n_j = max(n_j, 0.0)
            on_b += braked_w[j] * n_j
            on_d += driven_w[j] * n_j
        wind_ok = np.isfinite(w) and np.isfinite(d)
        for k in range(2):
            b = x[i, _C_BRAKE0 + k]
            braked = b >= 0.5
            along = np.cos(d) if k == 0 else np.sin(d)
            fk = abs(q * along * abs(along) * p[area_at + k])
            if k == 0:
                h = p[_P_ADH_T] * (on_b if braked else on_d)
                ok = wind_ok and np.isfinite(b) and loads_ok
            else:
                share = p[_P_SHARE_B] if braked else p[_P_SHARE_D]
                h = p[_P_ADH_G] * share * (p[_P_GANTRY_W] + max(m, 0.0)) * p[_P_G]
                if x[i, _C_CLAMPS] >= 0.5:
                    h += p[_P_CLAMP]
                if x[i, _C_PIN] >= 0.5:
                    h += p[_P_PIN]
                ok = wind_ok and np.isfinite(b) and np.isfinite(m)
            mk = h / fk if fk > 0.0 else np.inf
            hold[i, k], force[i, k], margin[i, k] = h, fk, mk
            if ok:
                f |= _KNOWN_T << k
                if mk < p[_P_ALARM]:
                    f |= (_MARGIN_DANGER << k) | _DANGER | _FIRED
                elif mk < p[_P_WARN]:
                    f |= (_MARGIN_WARN << k) | _FIRED
            v = x[i, _C_SPEED0 + k]
            pos = x[i, _C_POS0 + k]
            if abs(v) > p[_P_OVER] * p[_P_RATED + k]:
                f |= (_OVERSPEED << k) | _DANGER | _FIRED
            if braked and abs(v) > p[_P_MOVING]:
                f |= (_BRAKED_MOVING << k) | _DANGER | _FIRED
            reach = v * p[_P_HORIZON]
            rated = p[_P_BUFFER + k]
            low, high = p[_P_LOW + k], p[_P_HIGH + k]
            if (v > rated and high - pos <= reach) or (-v > rated and pos - low <= -reach):
                f |= (_IMPACT << k) | _DANGER | _FIRED
            stroke = p[_P_STROKE + k]
            if pos > high + stroke or pos < low - stroke:
                f |= (_EXHAUSTED << k) | _DANGER | _FIRED
        working = x[i, _C_BRAKE0] < 0.5 or x[i, _C_BRAKE0 + 1] < 0.5
        for c in (_C_TT, _C_GT, _C_HS):
            if abs(x[i, c]) > 0.0:
                working = True
        g = gust[i]
        if np.isfinite(g):
            f |= _GUST_KNOWN
            if working and g > limits[i, 1]:
                f |= _WIND_DANGER | _DANGER | _FIRED
            elif working and g > limits[i, 0]:
                f |= _WIND_WARN | _FIRED
        if stop[i]:
            f |= _STOP | _FIRED
        if cycles[i] >= p[_P_CYCLES]:
            f |= _DISAGREES | _FIRED
        for j in range(4):
            if x[i, _C_GAP0 + j] > p[_P_GAP]:
                f |= (_LIFT << j) | _DANGER | _FIRED
        flags[i] = f


def assess_storm_batch(
    crane: CraneSpec,
    channels: Mapping[str, np.ndarray] | np.ndarray,
    wheel_loads: np.ndarray,
    hoisted_mass: np.ndarray,
    gust: np.ndarray,
    disagreement_cycles: np.ndarray | None = None,
    stop_recommended: np.ndarray | None = None,
    adhesion_factor: float = 1.0,
    horizon: float = 0.02,
) -> list[StormResult]:
    """Verdict, criteria, messages and storm indicators per crane.

    Parameters
    ----------
    crane
        The cranes' spec (thresholds in ``crane.safety``).
    channels
        Channel name -> shape ``(n,)`` values, NaN (or a missing name) where a crane did not
        send it, names from :data:`CHANNELS`; or :func:`channel_matrix`'s array.
    wheel_loads
        The estimated wheel loads, shape ``(n, 4)`` in ``WHEELS`` order [N].
    hoisted_mass
        Gate and lifting beam on the rope, shape ``(n,)`` [kg].
    gust
        Running mean of the measured wind over ``gust_window``, shape ``(n,)`` [m/s].
    disagreement_cycles
        Consecutive model steps, this one included, in which the estimate disagreed with a
        direct measurement (:func:`disagreement`); None: not tracked.
    stop_recommended
        Whether the operating advisor recommends stopping, shape ``(n,)``.
    adhesion_factor
        Rail state multiplying the wheel-rail adhesion (1 dry, about 0.55 wet).
    horizon
        Time to the next judgement [s]: a carriage that reaches its end within it at a speed
        above the buffer's rating is an impact now (the model step is coarser than the
        buffer's stroke at runaway speeds).
    """
    c = _constants(crane)
    lim = crane.safety
    loads = np.ascontiguousarray(wheel_loads, dtype=np.float64)
    n = loads.shape[0]
    x = np.ascontiguousarray(_matrix(channels, n), dtype=np.float64)
    mass = np.ascontiguousarray(hoisted_mass, dtype=np.float64)
    gust = np.ascontiguousarray(gust, dtype=np.float64)
    limits = np.array([c.wind_limits(m) for m in mass.tolist()], dtype=np.float64).reshape(n, 2)
    cycles = (
        np.zeros(n, dtype=np.int64)
        if disagreement_cycles is None
        else np.ascontiguousarray(disagreement_cycles, dtype=np.int64)
    )
    stop = (
        np.zeros(n, dtype=np.bool_)
        if stop_recommended is None
        else np.ascontiguousarray(stop_recommended, dtype=np.bool_)
    )
    flags = np.zeros(n, dtype=np.int64)
    margin, hold, force = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    _kernel(
        x,
        loads,
        mass,
        gust,
        limits,
        cycles,
        stop,
        c.params(adhesion_factor, horizon),
        c.braked_wheels,
        c.driven_wheels,
        flags,
        margin,
        hold,
        force,
    )
    flag_list = flags.tolist()
    margin_t, margin_g = margin[:, _T].tolist(), margin[:, _G].tolist()
    gust_list, limit_list = gust.tolist(), limits.tolist()
    # Python lists, not numpy scalars, in the per-crane loop (an element of an array costs
    # about ten times a list's); the rows only where a criterion fired
    fired = [i for i, f in enumerate(flag_list) if f & _FIRED]
    if fired:
        rows = np.asarray(fired)
        x_l = x[rows].tolist()  # whole rows: a crane's few columns are read in Python below
        margin_l, hold_l, force_l = margin[rows].tolist(), hold[rows].tolist(), force[rows].tolist()
        cycles_l = cycles[rows].tolist()
        row_of = {i: r for r, i in enumerate(fired)}
    out: list[StormResult] = []
    for i in range(n):
        f = flag_list[i]
        shown: dict[str, float] = {}
        if f & _KNOWN_T:
            shown["brake_margin_trolley"] = margin_t[i]
        if f & _KNOWN_G:
            shown["brake_margin_gantry"] = margin_g[i]
        if f & _GUST_KNOWN:
            shown["gust"] = gust_list[i]
            shown["gust_pre_alarm"], shown["gust_alarm"] = limit_list[i]
        if not f & _FIRED:  # most rows of a batch fire nothing: no messages to write
            out.append(StormResult(Verdict.SAFE, (), [], shown))
            continue
        r = row_of[i]
        xi = x_l[r]
        criteria: list[str] = []
        messages: list[str] = []
        runaway: list[tuple[str, float]] = []
        if f & _ANY_LIFT:
            for j, w in enumerate(WHEELS):
                if f & (_LIFT << j):
                    criteria.append("lift_off")
                    messages.append(
                        f"{w} wheel measured off its rail (gap {xi[_GAPS[j]] * 1e3:.1f} mm, "
                        f"tolerance {lim.rail_gap_tolerance * 1e3:g} mm)"
                    )
        if f & _ANY_RUNAWAY:
            for j, k in enumerate(storm.CARRIAGES):
                v = xi[_SPEED[j]]
                if f & (_BRAKED_MOVING << j):
                    runaway.append((k, v))
                    messages.append(f"{k} runaway: {v:+.2f} m/s with its brake applied")
                elif f & (_OVERSPEED << j):
                    runaway.append((k, v))
                    messages.append(
                        f"{k} runaway: {v:+.2f} m/s, above {1 + lim.runaway_overspeed:g} x its "
                        f"rated {c.rated[j]:g} m/s"
                    )
        if runaway:
            criteria.append("runaway")
        if f & _ANY_END:
            for j, k in enumerate(storm.CARRIAGES):
                if f & (_IMPACT << j):
                    criteria.append("buffer_impact")
                    messages.append(
                        f"{k} into its end buffer at {abs(xi[_SPEED[j]]):.2f} m/s "
                        f"(rated {c.buffer_speed[j]:g} m/s)"
                    )
                elif f & (_EXHAUSTED << j):
                    at = xi[_POSITION[j]]
                    past = at - c.high[j] if at > c.high[j] else c.low[j] - at
                    criteria.append("buffer_impact")
                    messages.append(
                        f"{k} {past:.2f} m past its travel end: the buffer's stroke of "
                        f"{c.stroke[j]:g} m is exhausted"
                    )
        if f & _ANY_MARGIN:
            for j, k in enumerate(storm.CARRIAGES):
                if f & ((_MARGIN_DANGER | _MARGIN_WARN) << j):
                    alarm = bool(f & (_MARGIN_DANGER << j))
                    word = "alarm" if alarm else "warning"
                    limit = lim.brake_margin_alarm if alarm else lim.brake_margin_warning
                    how = "brakes" if xi[_BRAKE[j]] >= 0.5 else "drive"
                    criteria.append("brake_margin")
                    messages.append(
                        f"{k} brake margin {margin_l[r][j]:.2f} ({how} "
                        f"{hold_l[r][j] / 1e3:,.1f} kN against {force_l[r][j] / 1e3:,.1f} kN "
                        f"of wind along its rails; {word} "
                        f"below {limit:g})"
                    )
        if f & (_WIND_DANGER | _WIND_WARN):
            alarm = bool(f & _WIND_DANGER)
            word, limit = ("alarm", limit_list[i][1]) if alarm else ("pre-alarm", limit_list[i][0])
            criteria.append("wind_limit")
            messages.append(
                f"working in a {gust_list[i]:.1f} m/s gust, above the in-service {word} "
                f"of {limit:.1f} m/s"
            )
        elif f & _STOP:
            criteria.append("wind_limit")
            messages.append("the operating advisor recommends stopping")
        if f & _DISAGREES:
            criteria.append("model_disagrees")
            messages.append(
                f"the estimate has disagreed with a direct measurement for {cycles_l[r]} model "
                f"steps (limit {lim.disagreement_cycles})"
            )
        verdict = Verdict.DANGER if f & _DANGER else Verdict.WARNING
        out.append(
            StormResult(verdict, tuple(dict.fromkeys(criteria)), messages, shown, tuple(runaway))
        )
    return out


def disagreement(
    channels: Mapping[str, np.ndarray] | np.ndarray,
    wheel_loads: np.ndarray,
    nominal_wheel_load: np.ndarray,
    crane: CraneSpec,
) -> np.ndarray:
    """Whether each crane's estimate disagrees with a direct measurement now, shape ``(n,)``.

    A wheel disagrees where its rail gap says lifted (beyond ``rail_gap_tolerance``) and the
    estimate loaded, or the reverse; or where a load cell's reading and the estimate differ
    by more than ``wheel_load_tolerance`` of the nominal load.
    """
    lim = crane.safety
    loads = np.asarray(wheel_loads, dtype=float)
    x = _matrix(channels, loads.shape[0])
    gaps, cells = x[:, _GAPS], x[:, _CELLS]
    n0 = np.asarray(nominal_wheel_load, dtype=float)
    with np.errstate(invalid="ignore"):
        by_gap = np.isfinite(gaps) & ((gaps > lim.rail_gap_tolerance) != (loads <= 0.0))
        by_cell = np.abs(loads - cells) > lim.wheel_load_tolerance * np.abs(n0)
    return ((by_gap | by_cell) & np.isfinite(loads)).any(axis=1)


class GustMeter:
    """Running mean of each crane's measured wind over a window of sensor time.

    Parameters
    ----------
    window
        Length of the running mean [s] (WMO gust: 3 s).
    """

    def __init__(self, window: float) -> None:
        self.window = window
        self._held: dict[int, tuple[deque[tuple[float, float]], list[float]]] = {}

    def add(self, crane_id: int, time: float, wind: float) -> float:
        """Take one reading (NaN: none) at sensor ``time``; the gust [m/s] (NaN: no wind yet)."""
        held = self._held.get(crane_id)
        if held is None:
            held = self._held[crane_id] = (deque(), [0.0])
        readings, total = held
        if math.isfinite(wind):
            readings.append((time, wind))
            total[0] += wind
        while readings and readings[0][0] < time - self.window:
            total[0] -= readings.popleft()[1]
        if not readings:
            total[0] = 0.0
            return math.nan
        return total[0] / len(readings)

    def forget(self, crane_id: int) -> None:
        self._held.pop(crane_id, None)


class StormJudge:
    """The service's storm criteria: the per-crane state (gusts, disagreement counts) and
    :func:`assess_storm_batch` over the cranes of a model step.

    Parameters
    ----------
    crane
        The cranes' spec.
    adhesion_factor
        Rail state multiplying the wheel-rail adhesion (1 dry; about 0.55 wet).
    horizon
        The model step [s] (see :func:`assess_storm_batch`).
    """

    def __init__(self, crane: CraneSpec, adhesion_factor: float = 1.0, horizon: float = 0.02):
        if not 0.0 < adhesion_factor <= 1.0:
            raise ValueError(f"adhesion factor must be within (0, 1], got {adhesion_factor}")
        self.crane = crane
        self.adhesion_factor = adhesion_factor
        self.horizon = horizon
        self.gusts = GustMeter(crane.safety.gust_window)
        self._cycles: dict[int, int] = {}
        # compile (or load) the kernel now, not on the service's first verdict
        assess_storm_batch(crane, {}, np.zeros((1, 4)), np.zeros(1), np.full(1, np.nan))

    def judge(
        self,
        crane_ids: Sequence[int],
        times: Sequence[float],
        values: Sequence[Mapping[str, float]],
        wheel_loads: np.ndarray,
        hoisted_mass: Sequence[float],
        nominal_wheel_load: np.ndarray,
        stop_recommended: Sequence[bool] | None = None,
    ) -> list[StormResult]:
        """One model step of each crane: sensor ``times`` [s] and the ``values`` held then."""
        channels = channel_matrix(values)
        winds = channels[:, _COL["wind_speed"]].tolist()
        gust = np.array(
            [self.gusts.add(cid, t, w) for cid, t, w in zip(crane_ids, times, winds, strict=True)]
        )
        now = disagreement(channels, wheel_loads, nominal_wheel_load, self.crane).tolist()
        cycles = []
        for cid, d in zip(crane_ids, now, strict=True):
            k = self._cycles[cid] = self._cycles.get(cid, 0) + 1 if d else 0
            cycles.append(k)
        return assess_storm_batch(
            self.crane,
            channels,
            wheel_loads,
            np.asarray(hoisted_mass, dtype=float),
            gust,
            np.array(cycles),
            None if stop_recommended is None else np.asarray(stop_recommended, dtype=bool),
            self.adhesion_factor,
            self.horizon,
        )

    def forget(self, crane_id: int) -> None:
        """A crane's stream restarts (stale): its gust and disagreement count start over."""
        self.gusts.forget(crane_id)
        self._cycles.pop(crane_id, None)


def datagram_margin(margin: float, cap: float = 99.0) -> float:
    """A brake margin for the verdict datagram: capped (``inf`` -> ``cap``), NaN unknown."""
    return min(margin, cap) if not math.isnan(margin) else math.nan
