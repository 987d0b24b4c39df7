"""The safe operating envelope plot: minimum wheel-load ratio over wind speed and torque."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from cranesense.spec import SafetyLimits


def envelope_figure(
    wind_speeds: np.ndarray,
    torques: np.ndarray,
    payload_masses: Sequence[float],
    ratio: np.ndarray,
    limits: SafetyLimits,
    title: str,
    sweeps: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
    point: tuple[float, float, int] | None = None,
    sliding: Sequence[float] | None = None,
) -> Figure:
    """One panel per payload mass with iso-lines of ``ratio[load, wind, torque]``.

    Colours keep their meaning across cranes (green 1, red 0: lift-off); the warning and alarm
    limits are drawn where the grid reaches them. ``sweeps`` = (label, wind speeds, ratio)
    lines go on an extra panel that reaches as far as lift-off; ``point`` = (wind speed [m/s],
    torque [N*m], panel index) marks a current state; ``sliding`` (one wind speed [m/s] per
    payload mass) marks where the wind along the girder overcomes what the trolley's drive can
    brake: beyond it the trolley is blown along the girder whatever the torque.
    """
    n = len(payload_masses) + (1 if sweeps else 0)
    fig = Figure(figsize=(4.8 * n, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n, squeeze=False)[0]
    norm = Normalize(0.0, 1.0)
    warn, alarm = 1.0 - limits.wheel_load_warning, 1.0 - limits.wheel_load_alarm
    filled = None
    for k, mass in enumerate(payload_masses):
        ax = axes[k]
        grid = ratio[k].T  # torque rows, wind columns
        lowest = float(np.min(grid))
        levels = np.linspace(min(lowest, 0.999), 1.0, 11)
        filled = ax.contourf(
            wind_speeds, torques / 1e3, grid, levels=levels, cmap="RdYlGn", norm=norm
        )
        iso = ax.contour(
            wind_speeds, torques / 1e3, grid, levels=levels[1:-1:2], colors="black", linewidths=0.6
        )
        ax.clabel(iso, fmt="%.3f", fontsize=7)
        for value, colour in ((warn, "#b8860b"), (alarm, "#d1495b"), (0.0, "black")):
            if lowest <= value:
                ax.contour(
                    wind_speeds, torques / 1e3, grid, levels=[value], colors=colour, linewidths=2.0
                )
        if sliding is not None and math.isfinite(sliding[k]) and sliding[k] <= wind_speeds.max():
            ax.axvspan(sliding[k], wind_speeds.max(), color="#5a189a", alpha=0.15, lw=0)
            ax.axvline(sliding[k], color="#5a189a", linestyle="--", linewidth=1.5)
            ax.text(
                sliding[k], torques.max() / 1e3, f" slides from {sliding[k]:.1f} m/s",
                color="#5a189a", fontsize=8, va="top",
            )  # fmt: skip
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
    if filled is not None:
        bar = fig.colorbar(
            ScalarMappable(norm=norm, cmap="RdYlGn"),
            ax=list(axes[:-1] if sweeps else axes),
            shrink=0.9,
        )
        bar.set_label("minimum wheel load / nominal")
    if sweeps:
        ax = axes[-1]
        for label, speeds, values in sweeps:
            ax.plot(speeds, values, marker=".", label=label)
        ax.axhline(warn, color="#b8860b", linestyle="--", linewidth=1, label="warning")
        ax.axhline(alarm, color="#d1495b", linestyle="--", linewidth=1, label="alarm")
        ax.axhline(0.0, color="black", linewidth=1, label="lift-off")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("mean wind speed [m/s]")
        ax.set_ylabel("minimum wheel load / nominal")
        ax.set_title("beyond the grid: where lift-off starts", fontsize=10)
        ax.legend(fontsize=7, loc="lower left")
        ax.grid(alpha=0.3)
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
        os.chmod(tmp, 0o644)  # mkstemp makes it private
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
