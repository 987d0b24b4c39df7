"""Predicted against actual over time for one scored run (paper Figure 7), with the MC band.

Drawn on a bare matplotlib ``Figure`` with the Agg canvas: no display, no pyplot state.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cranesense.surrogate.evaluation import RunTrace

_UNITS = {"lateral_offset": ("mm", 1e3), "vertical_lift": ("mm", 1e3)}


def trace_figure(trace: RunTrace, title: str, level: float = 0.95) -> Figure:
    """A panel per output (six, ten with the corner loads): actual and predicted series, and
    the MC-dropout band."""
    rows = (len(trace.outputs) + 1) // 2
    fig = Figure(figsize=(11, 2.8 * rows + 0.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 2, sharex=True).ravel()
    t = trace.time
    for ax in axes[len(trace.outputs) :]:
        ax.set_visible(False)
    for j, (ax, name) in enumerate(zip(axes, trace.outputs, strict=False)):
        unit, k = _UNITS.get(name, ("kN", 1e-3))
        if trace.lower is not None and trace.upper is not None:
            ax.fill_between(
                t,
                trace.lower[:, j] * k,
                trace.upper[:, j] * k,
                color="#f4a261",
                alpha=0.35,
                lw=0,
                label=f"MC dropout {level:.0%} band",
            )
        ax.plot(t, trace.actual[:, j] * k, color="#1f4e99", lw=1.4, label="reduced model (actual)")
        ax.plot(t, trace.predicted[:, j] * k, color="#d1495b", lw=1.1, ls="--", label="surrogate")
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
    for ax in axes[len(trace.outputs) - 2 : len(trace.outputs)]:
        ax.set_xlabel("time [s]")
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    return fig


def save_trace_figure(trace: RunTrace, path: str | Path, title: str, level: float = 0.95) -> Path:
    """Draw :func:`trace_figure` and write it as PNG."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    trace_figure(trace, title, level).savefig(out, dpi=110)
    return out
