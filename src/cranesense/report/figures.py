"""The run figure: wheel loads against their bands, wind, and the trolley offsets.

Drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas, so nothing needs a
display and no pyplot state is touched.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import textwrap
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from cranesense.spec import CraneSpec, SafetyLimits

PANEL_WHEELS: tuple[str, ...] = ("RR", "RL", "FR", "FL")
"""Wheels in panel order, as the paper's Figures 8-11."""
OFFSET_PANEL = "offsets"
"""Label of the fifth panel (lateral offset and vertical lift, paper Figure 12)."""

_LOAD = "#1f4e99"
_WIND = "#7f7f7f"
_NOMINAL = "#222222"
_WARN = "#f2c14e"
_ALARM = "#d1495b"
_LIFT = "#2a9d8f"
_SAFE = "#e8f4ea"
_WARN_ALPHA = 0.25


def _legend_handles(limits: SafetyLimits, with_wind: bool) -> list[Line2D | Patch]:
    warn, alarm = limits.wheel_load_warning * 100, limits.wheel_load_alarm * 100
    handles: list[Line2D | Patch] = [
        Line2D([], [], color=_LOAD, lw=1.3, label="wheel load"),
        Line2D([], [], color=_NOMINAL, lw=1.0, ls="--", label="nominal"),
        Patch(color=_SAFE, label=f"within ±{warn:g}%"),
        Patch(color=_WARN, alpha=_WARN_ALPHA, label=f"warning ±{warn:g}-{alarm:g}%"),
        Line2D([], [], color=_ALARM, lw=0.9, ls=":", label=f"alarm ±{alarm:g}%"),
    ]
    if with_wind:
        handles.append(Line2D([], [], color=_WIND, lw=0.8, label="wind speed (right axis)"))
    return handles


def run_figure(
    channels: Mapping[str, np.ndarray],
    nominal_wheel_load: Mapping[str, float],
    limits: SafetyLimits,
    title: str,
) -> Figure:
    """Five panels over a shared time axis.

    Parameters
    ----------
    channels : Mapping[str, np.ndarray]
        Run columns; needs ``time``, ``wheel_load_<W>`` for each wheel, ``lateral_offset``
        and ``vertical_lift``; ``wind_speed`` is drawn where present.
    nominal_wheel_load : Mapping[str, float]
        Static load per wheel [N].
    limits : SafetyLimits
        Bands and limit lines.
    title : str
        Figure title.

    Returns
    -------
    Figure
        Panels 1-4: load of wheels RR, RL, FR, FL [kN] with the nominal line, the
        warning band (within ``wheel_load_warning``) and the alarm band (up to
        ``wheel_load_alarm``), wind speed [m/s] on a twin axis. Panel 5: lateral offset
        and vertical lift [mm] with their limits. Each main axes has the label
        ``wheel_load_<W>`` or ``"offsets"``.

    Raises
    ------
    KeyError
        If a needed channel or a wheel's nominal load is missing.
    """
    needed = ["time", *(f"wheel_load_{w}" for w in PANEL_WHEELS), "lateral_offset"]
    needed.append("vertical_lift")
    missing = [n for n in needed if n not in channels]
    if missing:
        raise KeyError(f"run figure needs channels {missing}")
    t = np.asarray(channels["time"], dtype=float)
    wind = channels.get("wind_speed")

    fig = Figure(figsize=(10.0, 12.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(5, 1, sharex=True)
    wrapped = "\n".join(textwrap.fill(line, 95) for line in title.splitlines() or [""])
    fig.suptitle(wrapped, fontsize=12)
    for ax, wheel in zip(axes[:4], PANEL_WHEELS, strict=True):
        load = np.asarray(channels[f"wheel_load_{wheel}"], dtype=float)
        _wheel_panel(ax, t, load, float(nominal_wheel_load[wheel]), wheel, limits, wind)
    _offset_panel(
        axes[4],
        t,
        np.asarray(channels["lateral_offset"], dtype=float),
        np.asarray(channels["vertical_lift"], dtype=float),
        limits,
    )
    fig.legend(
        handles=_legend_handles(limits, wind is not None),
        loc="outside lower center",
        ncol=6,
        fontsize=8,
        frameon=False,
    )
    axes[4].set_xlabel("time [s]")
    if t.size:
        axes[4].set_xlim(float(np.nanmin(t)), float(np.nanmax(t)))
    return fig


def save_run_figure(
    path: str | os.PathLike[str],
    channels: Mapping[str, np.ndarray],
    nominal_wheel_load: Mapping[str, float],
    limits: SafetyLimits,
    title: str,
    dpi: int = 110,
) -> Path:
    """Draw :func:`run_figure` and write it as PNG (atomically); returns the path."""
    target = Path(path)
    fig = run_figure(channels, nominal_wheel_load, limits, title)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o644)
            fig.savefig(fh, format="png", dpi=dpi)
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return target


def _wheel_panel(
    ax: Axes,
    t: np.ndarray,
    load: np.ndarray,
    nominal: float,
    wheel: str,
    limits: SafetyLimits,
    wind: np.ndarray | None,
) -> None:
    ax.set_label(f"wheel_load_{wheel}")
    n0 = nominal / 1e3
    warn, alarm = limits.wheel_load_warning, limits.wheel_load_alarm
    ax.axhspan(n0 * (1 - warn), n0 * (1 + warn), color=_SAFE, zorder=0)
    for lo, hi in ((1 - alarm, 1 - warn), (1 + warn, 1 + alarm)):
        ax.axhspan(n0 * lo, n0 * hi, color=_WARN, alpha=_WARN_ALPHA, zorder=0)
    ax.axhline(n0, color=_NOMINAL, lw=1.0, ls="--")
    for sign in (-1, 1):
        ax.axhline(n0 * (1 + sign * alarm), color=_ALARM, lw=0.9, ls=":")
    ax.plot(t, load / 1e3, color=_LOAD, lw=1.3, label=f"wheel load {wheel}")
    ax.set_ylabel(f"{wheel} load [kN]")
    ax.set_title(f"wheel {wheel}, nominal {n0:,.1f} kN", fontsize=9, loc="left")
    ax.grid(True, lw=0.3, alpha=0.6)
    if wind is not None:
        tw = ax.twinx()
        # the twin is drawn over the bands; a thin, light line keeps the load readable
        tw.plot(t, np.asarray(wind, dtype=float), color=_WIND, lw=0.8, alpha=0.7)
        tw.set_ylabel("wind [m/s]", color=_WIND)
        tw.tick_params(axis="y", colors=_WIND)


def _offset_panel(
    ax: Axes, t: np.ndarray, lateral: np.ndarray, lift: np.ndarray, limits: SafetyLimits
) -> None:
    ax.set_label(OFFSET_PANEL)
    lim = limits.lateral_offset_limit * 1e3
    ax.plot(t, lateral * 1e3, color=_LOAD, lw=1.2, label="lateral offset")
    for sign in (-1, 1):
        ax.axhline(
            sign * lim,
            color=_ALARM,
            lw=0.9,
            ls=":",
            label=f"lateral limit ±{lim:g} mm" if sign > 0 else "_lim",
        )
    ax.set_ylabel("lateral offset [mm]", color=_LOAD)
    ax.set_title("trolley lateral offset and vertical lift of the CoM", fontsize=9, loc="left")
    ax.grid(True, lw=0.3, alpha=0.6)
    tw = ax.twinx()
    tol = limits.vertical_lift_tolerance * 1e3
    (line,) = tw.plot(t, lift * 1e3, color=_LIFT, lw=1.0, label="vertical lift")
    limit_line = tw.axhline(tol, color=_LIFT, lw=0.9, ls="--", label=f"lift tolerance {tol:g} mm")
    tw.set_ylabel("vertical lift [mm]", color=_LIFT)
    tw.tick_params(axis="y", colors=_LIFT)
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(
        [*handles, line, limit_line],
        [*labels, line.get_label(), limit_line.get_label()],
        loc="upper left",
        fontsize=7,
        ncol=4,
        framealpha=0.8,
    )


CARRIAGE_AXES: tuple[tuple[str, str, str], ...] = (
    ("trolley", "trolley_speed", "trolley_x"),
    ("gantry", "gantry_speed", "gantry_y"),
)


def carriage_figure(channels: Mapping[str, np.ndarray], crane: CraneSpec) -> Figure | None:
    """Each carriage's speed against its rated speed and its position against its travel
    range, with the end-buffer force; None where the run has no carriage channels.

    Speed panels draw the rated speed and the runaway limit (``1 + runaway_overspeed`` times
    it); position panels the travel range's ends and, on a twin axis, the buffer force [kN].
    """
    present = [c for c in CARRIAGE_AXES if c[1] in channels and c[2] in channels]
    if not present or "time" not in channels:
        return None
    t = np.asarray(channels["time"], dtype=float)
    fig = Figure(figsize=(10.0, 3.0 * len(present)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(present), 2, squeeze=False)
    over = 1.0 + crane.safety.runaway_overspeed
    for row, (name, speed_key, pos_key) in zip(axes, present, strict=True):
        spec = crane.trolley if name == "trolley" else crane.gantry
        speed = np.asarray(channels[speed_key], dtype=float)
        ax = row[0]
        ax.plot(t, speed, color="#1f4e79", label=f"{name} speed")
        for sign in (1.0, -1.0):
            ax.axhline(sign * spec.max_speed, color="#b8860b", ls="--", lw=1)
            ax.axhline(sign * over * spec.max_speed, color="#d1495b", ls="--", lw=1)
        ax.set_ylabel(f"{name} speed [m/s]")
        ax.set_title(
            f"{name}: rated {spec.max_speed:g} m/s (gold), runaway beyond {over:g} x (red)",
            fontsize=9,
        )
        ax = row[1]
        ax.plot(t, np.asarray(channels[pos_key], dtype=float), color="#1f4e79", label="position")
        if spec.travel_range is not None:
            for end in spec.travel_range:
                ax.axhline(end, color="black", lw=1.5)
        ax.set_ylabel(f"{name} position [m]")
        force = channels.get(f"buffer_force_{name}")
        if force is not None:
            twin = ax.twinx()
            twin.plot(t, np.asarray(force, dtype=float) / 1e3, color="#d1495b", lw=1)
            twin.set_ylabel("end-buffer force [kN]", color="#d1495b")
        ax.set_title(f"{name}: position, travel range (black), buffer force (red)", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    return fig
