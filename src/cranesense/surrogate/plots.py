"""Predicted against actual over time for one scored run (paper Figure 7), with the MC band.

Drawn on a bare matplotlib ``Figure`` with the Agg canvas: no display, no pyplot state.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cranesense.surrogate.evaluation import RunTrace
from cranesense.surrogate.features import OUTPUTS

_UNITS = {"lateral_offset": ("mm", 1e3), "vertical_lift": ("mm", 1e3)}


def trace_figure(trace: RunTrace, title: str, level: float = 0.95) -> Figure:
    """Six panels: each output's actual and predicted series, and the MC-dropout band."""
    fig = Figure(figsize=(11, 8.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2, sharex=True).ravel()
    t = trace.time
    for j, (ax, name) in enumerate(zip(axes, OUTPUTS, strict=True)):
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
    for ax in axes[-2:]:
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
