"""The ``doe-report`` figures: scree plot, loadings heatmap, pairwise design coverage.

Drawn on bare :class:`matplotlib.figure.Figure` objects with the Agg canvas (no display, no
pyplot state) and saved atomically.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cranesense.doe.pca import PCAResult

_BAR = "#1f4e99"
_LINE = "#d1495b"
_OK = "#1f4e99"
_FAILED = "#d1495b"
_SCALE: dict[str, tuple[float, str]] = {
    "trolley_torque": (1e-3, "trolley torque [kN*m]"),
    "payload_mass": (1e-3, "gate mass [t]"),
    "wind_speed": (1.0, "mean wind speed [m/s]"),
    "wind_direction": (180.0 / np.pi, "wind direction [deg]"),
    "rope_length": (1.0, "rope length [m]"),
}
"""Factors drawn in engineering units: (factor to multiply by, axis label)."""


def scree_figure(result: PCAResult, variance: float, title: str) -> Figure:
    """Explained variance per component (bars) and cumulative (line) with the threshold."""
    ratio = result.explained_variance_ratio
    k = np.arange(1, ratio.size + 1)
    essential = result.essential(variance)
    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colors = [_BAR if i < essential else "#9db3d6" for i in range(ratio.size)]
    ax.bar(k, ratio * 100, color=colors, label="per component")
    ax.plot(k, np.cumsum(ratio) * 100, color=_LINE, marker="o", ms=4, label="cumulative")
    ax.axhline(
        variance * 100,
        color="#555555",
        ls=":",
        lw=1.0,
        label=f"{variance * 100:g}% of the variance",
    )
    for i, r in zip(k, ratio, strict=True):
        # inside a tall bar, where the cumulative line does not run
        inside = r > 0.08
        ax.annotate(
            f"{r * 100:.1f}",
            (i, r * 50 if inside else r * 100),
            ha="center",
            va="center" if inside else "bottom",
            fontsize=8,
            color="white" if inside else "black",
            xytext=(0, 0 if inside else 2),
            textcoords="offset points",
        )
    ax.set_xticks(k, [f"PC{i}" for i in k])
    ax.set_ylim(0, 105)
    ax.set_ylabel("explained variance [%]")
    ax.set_title(
        f"{title}\n{essential} components explain {variance * 100:g}% "
        f"({result.samples:,} samples, {len(result.channels)} channels)",
        fontsize=10,
    )
    ax.legend(loc="center right", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return fig


def loadings_figure(result: PCAResult, title: str) -> Figure:
    """Loadings (channel-component correlations) as a diverging heatmap, annotated."""
    load = result.loadings
    n_comp, n_ch = load.shape
    fig = Figure(figsize=(1.0 + 0.75 * n_comp, 1.2 + 0.42 * n_ch), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    image = ax.imshow(load.T, cmap="RdBu_r", vmin=-1.0, vmax=1.0, aspect="auto")
    for i in range(n_ch):
        for k in range(n_comp):
            v = load[k, i]
            ax.text(
                k,
                i,
                f"{v:.2f}",
                ha="center",
                va="center",
                fontsize=7,
                color="white" if abs(v) > 0.6 else "black",
            )
    pct = result.explained_variance_ratio * 100
    ax.set_xticks(range(n_comp), [f"PC{k + 1}\n{pct[k]:.1f}%" for k in range(n_comp)], fontsize=8)
    ax.set_yticks(range(n_ch), list(result.channels), fontsize=8)
    fig.colorbar(image, ax=ax, label="loading (correlation)", shrink=0.8)
    ax.set_title(title, fontsize=10)
    return fig


def design_figure(
    points: Mapping[str, np.ndarray],
    factors: list[str],
    failed: np.ndarray,
    title: str,
    ranges: Mapping[str, Sequence[float]] | None = None,
) -> Figure:
    """Pairwise scatter of the design factors, histograms on the diagonal; failed runs red.

    With the design's ``ranges`` the histogram bins fall on the Latin hypercube's strata, so a
    hypercube shows flat.
    """
    d = max(len(factors), 1)
    size = min(2.2 * d + 0.6, 13.0)
    fig = Figure(figsize=(size, size), layout="constrained")
    FigureCanvasAgg(fig)
    n = len(failed)
    marker = float(np.clip(600.0 / max(n, 1), 2.0, 25.0))
    axes = fig.subplots(d, d, squeeze=False, sharex="col", sharey="row")
    scaled = {f: np.asarray(points[f], dtype=float) * _SCALE.get(f, (1.0, f))[0] for f in factors}
    ok = ~failed
    for i, fy in enumerate(factors):
        for j, fx in enumerate(factors):
            ax = axes[i][j]
            ax.tick_params(labelsize=7)
            if i == j:
                # counts on a hidden axis of their own: the row's axis keeps the factor's values
                counts = ax.twinx()
                factor = _SCALE.get(fx, (1.0, fx))[0]
                span = (ranges or {}).get(fx)
                counts.hist(
                    scaled[fx],
                    bins=_bins(n),
                    range=None if span is None else (span[0] * factor, span[1] * factor),
                    color="#9db3d6",
                    edgecolor=_OK,
                    lw=0.5,
                )
                counts.set_yticks([])
                continue
            ax.scatter(scaled[fx][ok], scaled[fy][ok], s=marker, color=_OK, lw=0)
            if failed.any():
                ax.scatter(
                    scaled[fx][failed],
                    scaled[fy][failed],
                    s=marker * 2,
                    color=_FAILED,
                    marker="x",
                    lw=1.0,
                )
    for i, f in enumerate(factors):
        axes[d - 1][i].set_xlabel(_SCALE.get(f, (1.0, f))[1], fontsize=8)
        axes[i][0].set_ylabel(_SCALE.get(f, (1.0, f))[1], fontsize=8)
        if d > 1:
            # the diagonal has no scatter to set the shared row limits from
            other = 1 if i == 0 else 0
            lo, hi = scaled[f].min(), scaled[f].max()
            pad = 0.05 * (hi - lo) if hi > lo else 0.5
            axes[i][other].set_ylim(lo - pad, hi + pad)
    if not factors:
        axes[0][0].text(0.5, 0.5, "no factor varies", ha="center", va="center")
        axes[0][0].set_axis_off()
    note = f", {int(failed.sum())} failed (x)" if failed.any() else ""
    fig.suptitle(f"{title}{note}", fontsize=10)
    return fig


def _bins(n: int) -> int:
    # a divisor of the run count: each bin then holds whole strata of the hypercube
    divisors = [k for k in range(5, 21) if n % k == 0]
    return max(divisors) if divisors else min(max(n, 1), 10)


def save_figure(fig: Figure, target: Path, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG atomically (a temporary file moved over the target)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".png", dir=target.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format="png")
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return target
