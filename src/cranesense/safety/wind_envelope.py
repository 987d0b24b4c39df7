"""The whole crane's wind envelope: per wind direction, the mean speed at which each criterion
reaches DANGER, from the portal's and the carriages' statics.

A wind blowing towards ``theta`` (from ``+x``, counter-clockwise towards ``+y``) at speed ``v``
pushes each axis with its own component, ``q_x = 0.5 rho v^2 cos^2(theta)`` and ``q_y = 0.5
rho v^2 sin^2(theta)`` (the model's and :mod:`cranesense.safety.storm`'s convention), so every
closed form below is its along-the-axis value over ``|cos(theta)|`` or ``|sin(theta)|``:

* ``trolley_slide``: the wind along the girder over what holds the trolley (what its drive can
  brake, or its brakes) reaches ``1 / brake_margin_alarm``: ``v = v_x / |cos(theta)|`` with
  ``v_x = sqrt(2 F_hold / (alarm rho sum(C A f^2)))``;
* ``gantry_slide``: the same for the gantry along its rails on its brakes (and clamps),
  ``v_y / |sin(theta)|``;
* ``overturning``: the portal's stability margin about the leeward rail or the leeward end
  reaches ``stability_margin_alarm`` (:mod:`cranesense.safety.stability`; the rigid base's
  resultant leaves its rectangle across a rail line or an end line, so the lower of the two);
* ``gantry_corner``: a corner's static load under the mean wind changes by
  ``corner_load_alarm`` of its load at rest (or the corner lifts, if that comes first): the
  four equal corner springs of :func:`~cranesense.safety.stability.static_corner_loads` with
  the wind's overturning moments ``q_x sum(C A h f^2)_x`` and ``q_y sum(C A h f^2)_y``,
  ``dN_c = M_x x_c / (4 a^2) + M_y y_c / (4 b^2)``.

Since a corner's change grows with the same moment that tips the portal, a ``corner_load_alarm``
below 1 always comes before overturning: with the trolley centred, at ``sqrt(corner_load_alarm *
stability_margin_alarm)`` times the overturning speed. The trolley's wheel criteria (paper
Table 3) need the gusts and the trolley's dynamics: they are simulated
(:func:`cranesense.doe.envelope.onset_wind_speeds`), not here. Speeds are mean speeds at the
scenario's reference height [m/s]; ``inf`` where a criterion never fires.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from cranesense.safety import stability as st
from cranesense.safety import storm
from cranesense.spec import CORNERS, WHEELS, CraneSpec

CRITERIA: tuple[str, ...] = (
    "trolley_wheel",
    "trolley_slide",
    "gantry_corner",
    "gantry_slide",
    "overturning",
)
"""The whole crane's criteria, in the order a tie is bound (the first listed wins)."""

STATICS: tuple[str, ...] = CRITERIA[1:]
"""The criteria with a closed form (the trolley's wheel criteria are simulated)."""

_CORNER_SIGNS = ((-1, -1), (-1, 1), (1, -1), (1, 1))  # (x, y) side of A1, A2, B1, B2


def _over(speed_along: float | np.ndarray, component: np.ndarray) -> np.ndarray:
    """``speed_along / |component|``: ``inf`` where the wind has no component on the axis."""
    c = np.abs(component)
    s = np.broadcast_to(np.asarray(speed_along, dtype=float), c.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(c > 1e-12, s / np.where(c > 1e-12, c, 1.0), np.inf)


def _speed(crane: CraneSpec, pressure: float) -> float:
    """The wind speed of a dynamic pressure [m/s] (``inf`` for ``inf``)."""
    if not math.isfinite(pressure):
        return math.inf
    return math.sqrt(2.0 * max(pressure, 0.0) / crane.aerodynamics.air_density)


def statics_onsets(
    crane: CraneSpec,
    directions: Sequence[float] | np.ndarray,
    hoisted_mass: float,
    trolley_x: float,
    wheel_loads: Mapping[str, float],
    clamps: bool = False,
    trolley_braked: bool = False,
) -> dict[str, np.ndarray]:
    """The closed-form DANGER onsets per wind direction [m/s], keyed by ``STATICS``.

    Parameters
    ----------
    crane
        A crane with a portal (``[gantry]`` span, base and the rest).
    directions
        Directions towards which the wind blows [rad from +x].
    hoisted_mass
        Everything on the rope, gate and lifting beam [kg].
    trolley_x
        Trolley position from mid-span [m].
    wheel_loads
        The trolley's static wheel loads for ``hoisted_mass`` [N], by wheel name.
    clamps
        The gantry's rail clamps set as well as its brakes.
    trolley_braked
        The trolley held by its brakes; otherwise by what its drive can brake (a trolley in
        operation, as the simulated runs have it).

    Raises
    ------
    ValueError
        On a crane without a portal or a non-finite direction.
    """
    if not crane.gantry.has_portal:
        raise ValueError(
            f"crane {crane.name!r} has no portal: its [gantry] lacks span, base and the rest"
        )
    theta = np.asarray(directions, dtype=float)
    if not np.all(np.isfinite(theta)):
        raise ValueError("wind directions must be finite")
    cos, sin = np.cos(theta), np.sin(theta)
    lim = crane.safety
    loads = [float(wheel_loads[w]) for w in WHEELS]

    hold_t = storm.trolley_hold(crane, loads, trolley_braked) / lim.brake_margin_alarm
    along_x = storm.sliding_wind_speed(
        crane, hold_t, st.sliding_drag_area(crane, "trolley", hoisted_mass)
    )
    hold_g = storm.gantry_hold(crane, hoisted_mass, True, clamps) / lim.brake_margin_alarm
    along_y = storm.sliding_wind_speed(
        crane, hold_g, st.sliding_drag_area(crane, "gantry", hoisted_mass)
    )

    kx = st.overturning_per_pressure(st.wind_parts(crane, "x", hoisted_mass))
    ky = st.overturning_per_pressure(st.wind_parts(crane, "y", hoisted_mass))

    def tip(direction: str, k: float) -> float:
        stab = st.stabilising_moment(crane, direction, trolley_x, hoisted_mass)
        if k <= 0.0:
            return math.inf
        return _speed(crane, max(stab, 0.0) / (lim.stability_margin_alarm * k))

    tip_x = np.where(cos >= 0.0, tip("+x", kx), tip("-x", kx))
    tip_y = np.where(sin >= 0.0, tip("+y", ky), tip("-y", ky))
    overturning = np.minimum(_over(tip_x, cos), _over(tip_y, sin))

    # corner load change per unit reference pressure, every corner in contact
    ga = crane.gantry
    a, b = ga.span / 2.0, ga.base / 2.0
    n0 = st.static_corner_loads(crane, trolley_x, hoisted_mass)
    mx, my = cos * np.abs(cos) * kx, sin * np.abs(sin) * ky  # moments per pressure [m^3]
    worst_change = np.zeros_like(theta)
    worst_drop = np.zeros_like(theta)
    for corner, (sx, sy) in zip(CORNERS, _CORNER_SIGNS, strict=True):
        d = (mx * sx / (4.0 * a) + my * sy / (4.0 * b)) / max(n0[corner], 1e-9)
        worst_change = np.maximum(worst_change, np.abs(d))
        worst_drop = np.maximum(worst_drop, -d)
    with np.errstate(divide="ignore"):
        q_alarm = np.where(worst_change > 0.0, lim.corner_load_alarm / worst_change, np.inf)
        q_lift = np.where(worst_drop > 0.0, 1.0 / worst_drop, np.inf)
    q_corner = np.minimum(q_alarm, q_lift)
    corner = np.sqrt(2.0 * q_corner / crane.aerodynamics.air_density)

    return {
        "trolley_slide": _over(along_x, cos),
        "gantry_corner": corner,
        "gantry_slide": _over(along_y, sin),
        "overturning": overturning,
    }


def binding(onsets: Mapping[str, np.ndarray]) -> tuple[np.ndarray, list[str | None]]:
    """The boundary (lowest onset) per direction and the criterion that gives it.

    ``onsets`` maps criterion names (any of ``CRITERIA``) to onsets per direction [m/s] with
    ``inf`` (or NaN) where the criterion never fires; a direction where none fires has
    boundary ``inf`` and binding ``None``. Ties go to the criterion listed first in
    ``CRITERIA``.
    """
    names = [c for c in CRITERIA if c in onsets]
    unknown = sorted(set(onsets) - set(CRITERIA))
    if unknown:
        raise ValueError(f"unknown criteria {unknown}; expected some of {list(CRITERIA)}")
    if not names:
        raise ValueError("no criteria to bind")
    table = np.vstack([np.asarray(onsets[c], dtype=float) for c in names])
    table = np.where(np.isnan(table), np.inf, table)
    boundary = table.min(axis=0)
    first = table.argmin(axis=0)
    return boundary, [
        names[int(i)] if math.isfinite(v) else None for i, v in zip(first, boundary, strict=True)
    ]
