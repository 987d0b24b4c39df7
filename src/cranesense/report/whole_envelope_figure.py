"""The whole crane's wind envelope plot: a polar map of wind direction x mean speed, coloured by
the criterion that binds beyond the boundary."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

COLOURS: dict[str, str] = {
    "trolley_wheel": "#d1495b",
    "trolley_slide": "#5a189a",
    "gantry_corner": "#edae49",
    "gantry_slide": "#00798c",
    "overturning": "#30343f",
}
"""One colour per criterion, kept across cranes."""

LABELS: dict[str, str] = {
    "trolley_wheel": "trolley wheel (Table 3, simulated gusts)",
    "trolley_slide": "trolley slides along the girder",
    "gantry_corner": "gantry corner load (static, mean wind)",
    "gantry_slide": "gantry slides along its rails",
    "overturning": "portal overturns",
}

SAFE = "#e9f5db"


def whole_envelope_figure(
    directions: np.ndarray,
    onsets: Mapping[str, np.ndarray],
    top: float,
    title: str,
    markers: Sequence[tuple[float, float]] = (),
) -> Figure:
    """Polar map of the DANGER onsets: angle = the direction the wind blows towards (0 = +x,
    across the rails towards rail B; 90 deg = +y, along the rails towards end 2), radius = mean
    wind speed [m/s] up to ``top``.

    ``directions`` [rad] is a fine, evenly spaced grid over the circle and ``onsets`` maps
    criterion names to their onsets on it (``inf`` where never). Inside the boundary (the lowest
    onset) the crane is safe; beyond it each direction is coloured by the criterion that binds
    there, and every criterion's own onset is drawn as a line. ``markers`` = (direction [rad],
    speed [m/s]) points, e.g. how far the trolley's wheel criteria were simulated without a
    DANGER.
    """
    names = list(onsets)
    table = np.vstack([np.asarray(onsets[c], dtype=float) for c in names])
    boundary = table.min(axis=0)
    bind = np.where(np.isfinite(boundary), table.argmin(axis=0), -1)  # -1: none fires
    fig = Figure(figsize=(8.6, 6.4), layout="constrained")
    FigureCanvasAgg(fig)
    fig.get_layout_engine().set(w_pad=0.25)  # the polar tick labels stick out of the axes
    ax = fig.add_subplot(projection="polar")
    closed = np.concatenate([directions, directions[:1] + 2 * math.pi])
    edge = np.concatenate([np.minimum(boundary, top), [min(boundary[0], top)]])
    ax.fill_between(closed, 0.0, edge, color=SAFE, linewidth=0)
    kind = np.concatenate([bind, bind[:1]])
    for k, c in enumerate(names):
        # each direction's cell from halfway to its neighbours, so that regions meet
        mask = kind == k
        if mask.any():
            ax.fill_between(
                closed, edge, top, where=mask, color=COLOURS[c], alpha=0.45, linewidth=0,
                step="mid",
            )  # fmt: skip

    def ring(values: np.ndarray) -> np.ndarray:
        v = np.where(np.isfinite(values), values, np.nan)
        return np.concatenate([v, v[:1]])

    for k, c in enumerate(names):
        ax.plot(closed, ring(table[k]), color=COLOURS[c], linewidth=1.0, linestyle="--")
    ax.plot(closed, ring(boundary), color="black", linewidth=2.0)
    if markers:
        th, v = zip(*markers, strict=True)
        ax.plot(th, v, linestyle="none", marker="o", markersize=3.5, color=COLOURS["trolley_wheel"])
    ax.set_ylim(0.0, top)
    ax.set_theta_zero_location("E")
    ax.set_theta_direction(1)
    ax.set_xticks(np.radians(np.arange(0, 360, 45)))
    ax.set_xticklabels(["+x", "45", "+y", "135", "-x", "225", "-y", "315"])
    ax.set_rlabel_position(67.5)
    ax.tick_params(axis="y", labelsize=8)
    ax.grid(alpha=0.4)
    handles = [Patch(facecolor=SAFE, edgecolor="black", label="safe (inside the boundary)")]
    handles += [
        Patch(facecolor=COLOURS[c], alpha=0.45, label=f"binds: {LABELS[c]}")
        for c in names
        if np.any(bind[np.isfinite(boundary)] == names.index(c))
    ]
    handles += [Line2D([], [], color="black", linewidth=2.0, label="boundary (first DANGER)")]
    handles += [
        Line2D([], [], color=COLOURS[c], linewidth=1.0, linestyle="--", label=f"onset: {c}")
        for k, c in enumerate(names)
        if np.any(table[k] <= top)
    ]
    if markers:
        handles.append(
            Line2D([], [], linestyle="none", marker="o", markersize=3.5,
                   color=COLOURS["trolley_wheel"],
                   label="trolley wheels simulated to here: no DANGER")
        )  # fmt: skip
    fig.legend(handles=handles, loc="outside right center", fontsize=8, frameon=False)
    ax.set_title(
        "mean wind speed [m/s] by the direction it blows towards [deg]\n"
        "+x: across the rails towards rail B; +y: along the rails towards end 2",
        fontsize=9,
    )
    fig.suptitle(title, fontsize=10)
    return fig
