"""The portal's stability margin against wind speed, one line per wind direction."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from cranesense.spec import SafetyLimits


def stability_figure(
    wind_speeds: np.ndarray,
    margins: Mapping[str, np.ndarray],
    limits: SafetyLimits,
    title: str,
    sliding: Mapping[str, float] | None = None,
) -> Figure:
    """Stabilising over overturning moment against the steady wind speed.

    ``margins`` maps a direction's label to its margin at ``wind_speeds`` [m/s]; the warning
    and DANGER limits are drawn as dashed lines; ``sliding`` (label -> wind speed) marks where
    something slides first (vertical dotted lines).
    """
    fig = Figure(figsize=(7.5, 4.8))
    ax = fig.add_subplot(1, 1, 1)
    for k, (label, margin) in enumerate(margins.items()):
        # the second of each pair dashed: a symmetric portal draws both on one line
        ax.plot(
            wind_speeds,
            np.minimum(margin, 1e3),
            label=label,
            lw=1.8,
            ls="-" if k % 2 == 0 else "--",
        )
    ax.axhline(limits.stability_margin_warning, color="orange", ls="--", lw=1.0,
               label=f"warning {limits.stability_margin_warning:.3g}")  # fmt: skip
    ax.axhline(limits.stability_margin_alarm, color="red", ls="--", lw=1.0,
               label=f"DANGER {limits.stability_margin_alarm:.3g}")  # fmt: skip
    for label, speed in (sliding or {}).items():
        if np.isfinite(speed) and wind_speeds[0] <= speed <= wind_speeds[-1]:
            ax.axvline(speed, color="grey", ls=":", lw=1.0)
            ax.annotate(label, (speed, 0.5), rotation=90, fontsize=7, color="grey",
                        ha="right", va="bottom")  # fmt: skip
    ax.set_yscale("log")
    ax.set_ylim(0.5, 100.0)
    ax.set_xlim(wind_speeds[0], wind_speeds[-1])
    ax.set_xlabel("steady wind speed at the reference height [m/s]")
    ax.set_ylabel("stabilising / overturning moment")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig
