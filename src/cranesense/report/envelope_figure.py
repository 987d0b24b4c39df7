"""The safe operating envelope plot: minimum wheel-load ratio over wind speed and torque."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cranesense.spec import SafetyLimits


def envelope_figure(
    wind_speeds: np.ndarray,
    torques: np.ndarray,
    payload_masses: Sequence[float],
    ratio: np.ndarray,
    limits: SafetyLimits,
    title: str,
    point: tuple[float, float, int] | None = None,
) -> Figure:
    """One panel per payload mass: filled contours of ``ratio[load, wind, torque]``.

    The warning and alarm limits (and lift-off, where reached) are drawn as labelled lines;
    ``point`` = (wind speed [m/s], torque [N*m], panel index) marks a current state.
    """
    fig = Figure(figsize=(5.2 * len(payload_masses), 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(payload_masses), squeeze=False)[0]
    levels = np.linspace(0.0, 1.0, 21)
    lines = sorted({0.0, 1.0 - limits.wheel_load_alarm, 1.0 - limits.wheel_load_warning})
    for k, (ax, mass) in enumerate(zip(axes, payload_masses, strict=True)):
        grid = ratio[k].T  # torque rows, wind columns
        filled = ax.contourf(
            wind_speeds,
            torques / 1e3,
            grid,
            levels=levels,
            cmap="RdYlGn",
            vmin=0.0,
            vmax=1.0,
            extend="both",
        )
        contour = ax.contour(
            wind_speeds,
            torques / 1e3,
            grid,
            levels=lines,
            colors=["black", "#d1495b", "#b8860b"][: len(lines)],
            linewidths=1.6,
        )
        ax.clabel(contour, fmt=lambda v: "lift-off" if v == 0 else f"{v:.0%}", fontsize=8)
        lowest = float(np.min(ratio[k]))
        ax.set_title(f"hoisted gate {mass / 1000:g} t: lowest ratio {lowest:.3f}", fontsize=10)
        ax.set_xlabel("mean wind speed [m/s]")
        ax.set_ylabel("trolley wheel torque [kN*m]")
        if point is not None and point[2] == k:
            ax.plot(
                point[0],
                point[1] / 1e3,
                marker="*",
                markersize=14,
                color="blue",
                markeredgecolor="white",
                label="current",
            )
            ax.legend(loc="lower left", fontsize=8)
    bar = fig.colorbar(filled, ax=list(axes), shrink=0.9)
    bar.set_label("minimum wheel load / nominal")
    fig.suptitle(title, fontsize=11)
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write a figure as PNG atomically (no half-written file after a crash)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format="png")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
