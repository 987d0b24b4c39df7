"""The portal's criteria in the service: measured corner loads and the girder-top wind.

Where a crane sends its portal's channels (:data:`CORNER_CHANNELS`, the bogie load cells or
leg load pins per corner, and :data:`GIRDER_WIND`, an anemometer on the girder top), each
model step judges, beside the trolley's criteria:

* with all four corner loads: ``corner_load_warning`` / ``corner_load_alarm`` against the
  static corner load for the trolley's position (``trolley_x``) and the hoisted load
  (``payload_mass``), ``corner_lift_off`` and ``stability_margin`` from the measured loads
  (:func:`cranesense.safety.portal_live.judge_corners`). Without ``trolley_x`` only the
  lift-off is judged (against the static load with the trolley at mid-span: a lifted corner
  reads about nothing wherever the trolley stands); the load change and the margin depend on
  the trolley's position and are not judged on an invented one;
* without the four loads but with the girder-top wind: ``stability_margin`` from the statics
  (:func:`cranesense.safety.stability.stability_margin`) in that wind, taken back to the
  scenario's reference height by the spec's height profile, across and along the rails by
  ``wind_direction`` (the lower of the two; without a direction, the lowest over the four
  directions). It needs ``trolley_x`` as well.

A crane without a portal in its spec, or one that sends none of these channels, is not judged
here. SI units: m, m/s, rad, kg, N.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from cranesense.safety import Verdict, storm
from cranesense.safety import stability as st
from cranesense.safety.portal_live import MARGIN_CAP, judge_corners
from cranesense.spec import CORNERS, CraneSpec

CORNER_CHANNELS: tuple[str, ...] = tuple(f"gantry_load_{c}" for c in CORNERS)
"""The measured corner loads [N], named as the model's output channels."""
GIRDER_WIND = "girder_wind_speed"
"""The girder-top anemometer [m/s]."""
PORTAL_COLUMNS: tuple[str, ...] = (*CORNER_CHANNELS, "stability_margin")
"""The portal's values of a verdict (sent and stored)."""


class PortalResult(NamedTuple):
    """One crane's portal judgement at one model step.

    ``indicators`` go into the verdict's values (datagram, store); ``portal`` is the
    verdict's ``portal`` object for HTTP and the live page (docs/interfaces.md): a dict, or
    a :class:`ClearedPortal` that reads as one.
    """

    verdict: Verdict
    criteria: tuple[str, ...]
    messages: list[str]
    indicators: dict[str, float]
    portal: Mapping[str, Any]


class ClearedPortal(Mapping[str, Any]):
    """The ``portal`` object of a crane the screen cleared, laid out when first read.

    The screen clears most cranes at every model step, while the HTTP API and the live page
    read a verdict's portal a few times a second: its dicts are made for those reads only.
    """

    __slots__ = ("_args", "_made")

    def __init__(
        self, loads: list[float], change: list[float], margin: float, trolley_x: float, span: float
    ) -> None:
        self._args = (loads, change, margin, trolley_x, span)
        self._made: dict[str, Any] | None = None

    def _dict(self) -> dict[str, Any]:
        if self._made is None:
            loads, change, margin, trolley_x, span = self._args
            self._made = {
                "corner_loads": dict(zip(CORNERS, loads, strict=True)),
                "corner_load_change": dict(zip(CORNERS, change, strict=True)),
                "lifted": [],
                "stability_margin": margin,
                "stability_margin_from": "corner_loads",
                "trolley_x": trolley_x,
                "span": span,
            }
        return self._made

    def __getitem__(self, key: str) -> Any:
        return self._dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._dict())

    def __len__(self) -> int:
        return len(self._dict())


class _Statics(NamedTuple):
    """The statics of one hoisted mass, linear in the trolley's position ``x`` [m]."""

    base: tuple[float, ...]  # static corner loads with the trolley at mid-span [N]
    slope: tuple[float, ...]  # their change per metre of trolley travel [N/m]
    weight: float  # on the ground rails [N]
    mx0: float  # sum(x N) of the trolley's loads at mid-span [N*m]
    mx_per_x: float  # its change per metre [N]
    my: float  # sum(y N) of the trolley's loads [N*m]


_SCREENED = (*CORNER_CHANNELS, "trolley_x")
_NANS = (math.nan,) * len(_SCREENED)

SCREEN = 0.98
"""Share of a limit at which a sample goes to the full judgement (the screen's formulas are
the same statics rearranged: its rounding must never hide a criterion that fires)."""


class PortalJudge:
    """The portal criteria of every crane on the spec ``crane`` (no state between samples).

    Each sample is screened with the statics cached per hoisted mass (a few products, as the
    service judges every crane at every model step); one that comes near any limit is judged
    by :func:`~cranesense.safety.portal_live.judge_corners`, which decides.
    """

    def __init__(self, crane: CraneSpec) -> None:
        self.crane = crane
        self.enabled = crane.gantry.has_portal
        # the girder-top speed over the scenario's reference speed: the statics take the latter
        self._girder_factor = (
            st.speed_factor(crane, crane.gantry.rail_height) if self.enabled else 1.0
        )
        self._statics: dict[float, _Statics] = {}
        self._rows: dict[float, tuple[float, ...]] = {}
        if self.enabled:
            lim, ga = crane.safety, crane.gantry
            self._screen_params = np.array(
                [
                    ga.span / 2.0,
                    ga.base / 2.0,
                    lim.wheel_load_tolerance,
                    lim.corner_load_warning,
                    lim.stability_margin_warning,
                    SCREEN,
                    MARGIN_CAP,
                ]
            )

    def _of(self, hoisted_mass: float) -> _Statics:
        s = self._statics.get(hoisted_mass)
        if s is None:
            at0 = st.static_corner_loads(self.crane, 0.0, hoisted_mass)
            at1 = st.static_corner_loads(self.crane, 1.0, hoisted_mass)
            mx0, my = st.trolley_moments(self.crane, 0.0, hoisted_mass)
            mx1, _ = st.trolley_moments(self.crane, 1.0, hoisted_mass)
            s = _Statics(
                tuple(at0[c] for c in CORNERS),
                tuple(at1[c] - at0[c] for c in CORNERS),
                storm.gantry_weight(self.crane, hoisted_mass),
                mx0,
                mx1 - mx0,
                my,
            )
            if len(self._statics) > 256:  # a payload channel that never repeats itself
                self._statics.clear()
            self._statics[hoisted_mass] = s
        return s

    def _row(self, hoisted_mass: float) -> tuple[float, ...]:
        """:meth:`_of` laid out for :func:`_screen`: base and slope per corner, weight, moments."""
        r = self._rows.get(hoisted_mass)
        if r is None:
            s = self._of(hoisted_mass)
            r = (*s.base, *s.slope, s.weight, s.mx0, s.mx_per_x, s.my)
            if len(self._rows) > 256:
                self._rows.clear()
            self._rows[hoisted_mass] = r
        return r

    def _screen_margin(self, s: _Statics, n: list[float], x: float) -> float:
        """The measured stability margin (the definition of ``measured_stability_margin``)."""
        ga = self.crane.gantry
        a, b = ga.span / 2.0, ga.base / 2.0
        mx = s.mx0 + s.mx_per_x * x
        best = MARGIN_CAP
        for stab, resist in (
            (s.weight * a - mx, 2 * a * (n[0] + n[1])),  # about rail B
            (s.weight * a + mx, 2 * a * (n[2] + n[3])),  # about rail A
            (s.weight * b - s.my, 2 * b * (n[0] + n[2])),  # about end 2
            (s.weight * b + s.my, 2 * b * (n[1] + n[3])),  # about end 1
        ):
            over = stab - resist
            if over * MARGIN_CAP > stab:
                best = min(best, stab / over)
        return best

    def judge(self, values: Mapping[str, float], hoisted_mass: float) -> PortalResult | None:
        """The portal criteria on one crane's held values, or None where it sends none."""
        if not self.enabled:
            return None
        loads = {c: values[n] for c, n in zip(CORNERS, CORNER_CHANNELS, strict=True) if n in values}
        wind = values.get(GIRDER_WIND)
        if not loads and wind is None:
            return None
        lim = self.crane.safety
        x = values.get("trolley_x")
        known_x = x is not None and math.isfinite(x)
        trolley_x = float(x) if known_x else 0.0
        s = self._of(hoisted_mass)
        nominal = {c: b0 + trolley_x * k for c, b0, k in zip(CORNERS, s.base, s.slope, strict=True)}
        change = {c: (n - nominal[c]) / nominal[c] for c, n in loads.items()}
        lifted = [c for c, n in loads.items() if n <= lim.wheel_load_tolerance * nominal[c]]
        margin = math.nan
        if known_x and len(loads) == len(CORNERS):
            margin = self._screen_margin(s, [loads[c] for c in CORNERS], trolley_x)
        verdict, criteria, messages = Verdict.SAFE, [], []
        near = (
            any(n <= lim.wheel_load_tolerance * nominal[c] / SCREEN for c, n in loads.items())
            or (
                known_x and any(abs(v) >= SCREEN * lim.corner_load_warning for v in change.values())
            )
            or margin < lim.stability_margin_warning / SCREEN
        )
        if near:
            j = judge_corners(self.crane, loads, trolley_x, hoisted_mass)
            margin = j.stability_margin if known_x else math.nan
            # without the trolley's position only the lift-off stands
            criteria = [c for c in j.criteria if known_x or c == "corner_lift_off"]
            messages = [m for m in j.messages if known_x or "lifted off" in m]
            if criteria:
                verdict = j.verdict if known_x else Verdict.DANGER
        source = "corner_loads" if math.isfinite(margin) else None
        if source is None and wind is not None and known_x:
            margin = self.wind_margin(wind, values.get("wind_direction"), trolley_x, hoisted_mass)
            source = "girder_wind"
            fired = None
            if margin <= lim.stability_margin_alarm:
                fired = Verdict.DANGER
            elif margin < lim.stability_margin_warning:
                fired = Verdict.WARNING
            if fired is not None:
                criteria.append("stability_margin")
                messages.append(f"stability margin {margin:.2f} in the girder-top wind")
                if fired.severity > verdict.severity:
                    verdict = fired
        indicators = {n: float(values.get(n, math.nan)) for n in CORNER_CHANNELS}
        indicators["stability_margin"] = float(margin)
        portal: dict[str, Any] = {
            "corner_loads": {c: float(v) for c, v in loads.items()},
            "corner_load_change": change if known_x else {},
            "lifted": lifted,
            "stability_margin": float(margin),
            "stability_margin_from": source,
            "trolley_x": trolley_x if known_x else None,
            "span": self.crane.gantry.span,
        }
        return PortalResult(verdict, tuple(dict.fromkeys(criteria)), messages, indicators, portal)

    def judge_batch(
        self, values: Sequence[Mapping[str, float]], hoisted_mass: Sequence[float]
    ) -> list[PortalResult | None]:
        """:meth:`judge` of many cranes at one model step: the same results, in order.

        The screen runs over the batch as arrays; a crane it does not clear (one near a
        limit, or without all four corner loads and the trolley's position) is judged by
        :meth:`judge`.
        """
        n = len(values)
        if not self.enabled or n == 0:
            return [None] * n
        x = np.array([list(map(v.get, _SCREENED, _NANS)) for v in values], dtype=float)
        stat = np.array([self._row(m) for m in hoisted_mass], dtype=float)
        change = np.empty((n, 4))
        margin = np.empty(n)
        screened = np.empty(n, dtype=np.bool_)
        lifted = np.empty(n, dtype=np.bool_)
        _screen(x, stat, self._screen_params, change, margin, screened, lifted)
        loads, tx = x[:, :4], x[:, 4]
        span = self.crane.gantry.span
        out: list[PortalResult | None] = []
        rows = zip(
            screened.tolist(),
            loads.tolist(),
            change.tolist(),
            lifted.tolist(),
            margin.tolist(),
            tx.tolist(),
            strict=True,
        )
        for i, (quick, row, ch, any_lifted, m, t) in enumerate(rows):
            if not quick or any_lifted:
                out.append(self.judge(values[i], hoisted_mass[i]))
                continue
            indicators = dict(zip(CORNER_CHANNELS, row, strict=True))
            indicators["stability_margin"] = m
            out.append(
                PortalResult(Verdict.SAFE, (), [], indicators, ClearedPortal(row, ch, m, t, span))
            )
        return out

    def wind_margin(
        self,
        girder_wind: float,
        direction: float | None,
        trolley_x: float,
        hoisted_mass: float,
    ) -> float:
        """The statics' stability margin in the girder-top wind ``girder_wind`` [m/s] [-].

        The wind blows towards ``direction`` [rad] from ``+x``; None: the worst direction.
        Capped at :data:`~cranesense.safety.portal_live.MARGIN_CAP`.
        """
        v = abs(float(girder_wind)) / self._girder_factor
        if direction is None or not math.isfinite(direction):
            parts = [(v, d) for d in st.DIRECTIONS]
        else:
            vx, vy = v * math.cos(direction), v * math.sin(direction)
            parts = [(abs(vx), "+x" if vx >= 0 else "-x"), (abs(vy), "+y" if vy >= 0 else "-y")]
        margins = [
            float(st.stability_margin(self.crane, speed, d, trolley_x, hoisted_mass))
            for speed, d in parts
        ]
        return float(min(MARGIN_CAP, *margins))


def portal_channels(crane: CraneSpec, channels: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A run's channels with what a portal's sensors would read, for the emulator.

    The corner loads are the run's ``gantry_load_*`` (the reduced model's); the girder-top
    anemometer reads the run's ``wind_speed`` times the height profile's factor at the girder
    (``gantry.rail_height``; 1 with the preset's ``height_profile = "none"``). A crane without
    a portal gets no portal channels (the run's are NaN): the emulator sends none.
    """
    out = dict(channels)
    if not crane.gantry.has_portal:
        for name in (*CORNER_CHANNELS, GIRDER_WIND):
            out.pop(name, None)
        return out
    if "wind_speed" in out:
        factor = st.speed_factor(crane, crane.gantry.rail_height)
        out[GIRDER_WIND] = np.asarray(out["wind_speed"], dtype=float) * factor
    return out


@njit(cache=True, error_model="numpy")
def _screen(x, stat, p, change, margin, screened, lifted):
    """The screen of :meth:`PortalJudge.judge_batch`, one pass per crane.

    ``x``: the four corner loads (``CORNERS`` order) and ``trolley_x``; ``stat``: the rows of
    :meth:`PortalJudge._row`; ``p``: half span, half base, the lift tolerance, the corner load
    warning, the margin warning, :data:`SCREEN` and the margin's cap. The same operations in
    the same order as :meth:`PortalJudge.judge` and ``_screen_margin``.
    """
    a, b, tol, warn, margin_warn, screen, cap = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    for i in range(x.shape[0]):
        t = x[i, 4]
        finite = np.isfinite(t)
        near = False
        up = False
        for j in range(4):
            load = x[i, j]
            if not np.isfinite(load):
                finite = False
            nominal = stat[i, j] + t * stat[i, 4 + j]
            c = (load - nominal) / nominal
            change[i, j] = c
            if load <= tol * nominal / screen or abs(c) >= screen * warn:
                near = True
            if load <= tol * nominal:
                up = True
        weight, mx0, mx_per_x, my = stat[i, 8], stat[i, 9], stat[i, 10], stat[i, 11]
        mx = mx0 + mx_per_x * t
        n0, n1, n2, n3 = x[i, 0], x[i, 1], x[i, 2], x[i, 3]
        best = cap
        for k in range(4):
            if k == 0:  # about rail B
                stab, resist = weight * a - mx, 2 * a * (n0 + n1)
            elif k == 1:  # about rail A
                stab, resist = weight * a + mx, 2 * a * (n2 + n3)
            elif k == 2:  # about end 2
                stab, resist = weight * b - my, 2 * b * (n0 + n2)
            else:  # about end 1
                stab, resist = weight * b + my, 2 * b * (n1 + n3)
            over = stab - resist
            if over * cap > stab:
                v = stab / over
                if best == best and (v != v or v < best):  # NaN wins, as in np.minimum
                    best = v
        margin[i] = best
        if best < margin_warn / screen:
            near = True
        screened[i] = finite and not near
        lifted[i] = up
