"""The offline report: one self-contained HTML file with the paper's figure set.

Figures 8-11 (wind speed with each wheel load) and Figure 12 (lateral offset and lift) as
embedded PNGs, the Table 5-style state values at the worst moment, the verdict with its
reasons, and the crane spec (with provenance) and the scenario used. SI units in the data;
kN and mm in the figures and the table, as the paper has them.
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cranesense.report.figures import _offset_panel, _wheel_panel, carriage_figure
from cranesense.safety import Assessment
from cranesense.spec import WHEELS, CraneSpec, SafetyLimits

FIGURES: tuple[tuple[str, str], ...] = (
    ("figure-08-RR", "Figure 8: wind speed and the rear right wheel load"),
    ("figure-09-RL", "Figure 9: wind speed and the rear left wheel load"),
    ("figure-10-FR", "Figure 10: wind speed and the front right wheel load"),
    ("figure-11-FL", "Figure 11: wind speed and the front left wheel load"),
    ("figure-12-offsets", "Figure 12: lateral offset and vertical lift of the centre of mass"),
    ("figure-carriages", "Carriages: speed against rated speed, position against travel range"),
)
_COLOURS = {"SAFE": "#2e8b57", "WARNING": "#e0a100", "DANGER": "#c0392b", "UNKNOWN": "#8a8f98"}


def paper_figures(
    channels: Mapping[str, np.ndarray],
    nominal: Mapping[str, float],
    limits: SafetyLimits,
    crane: CraneSpec | None = None,
) -> dict[str, bytes]:
    """The figures as PNG bytes, keyed as :data:`FIGURES`: the paper's five, and with
    ``crane`` the carriages' speeds and positions where the run has them."""
    t = np.asarray(channels["time"], dtype=float)
    wind = channels.get("wind_speed")
    out: dict[str, bytes] = {}
    for key, title in FIGURES:
        if key == "figure-carriages":
            carriages = None if crane is None else carriage_figure(channels, crane)
            if carriages is not None:
                carriages.suptitle(title, fontsize=10)
                buf = io.BytesIO()
                carriages.savefig(buf, format="png", dpi=100)
                out[key] = buf.getvalue()
            continue
        fig = Figure(figsize=(8.0, 3.2), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        if key.endswith("offsets"):
            _offset_panel(
                ax,
                t,
                np.asarray(channels["lateral_offset"], float),
                np.asarray(channels["vertical_lift"], float),
                limits,
            )
        else:
            wheel = key.rsplit("-", 1)[1]
            _wheel_panel(
                ax,
                t,
                np.asarray(channels[f"wheel_load_{wheel}"], float),
                float(nominal[wheel]),
                wheel,
                limits,
                wind,
            )
        ax.set_xlabel("time [s]")
        fig.suptitle(title, fontsize=10)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        out[key] = buf.getvalue()
    return out


def _state_rows(a: Assessment, limits: SafetyLimits) -> list[dict[str, Any]]:
    fired: dict[str, list[str]] = {}
    for r in a.reasons:
        fired.setdefault(r.wheel or r.criterion, []).append(r.criterion)
    rows = [
        {
            "indicator": "Centre of gravity offset along Z (lateral offset)",
            "key": "lateral_offset",
            "value": a.lateral_offset * 1e3,
            "unit": "mm",
            "nominal": 0.0,
            "change": None,
            "max": a.lateral_offset_max * 1e3,
            "limit": f"±{limits.lateral_offset_limit * 1e3:g} mm",
            "fired": fired.get("lateral_offset", []),
        },
        {
            "indicator": "Centre of gravity offset along Y (vertical lift)",
            "key": "vertical_lift",
            "value": a.vertical_lift * 1e3,
            "unit": "mm",
            "nominal": 0.0,
            "change": None,
            "max": a.vertical_lift_max * 1e3,
            "limit": f"{limits.vertical_lift_tolerance * 1e3:g} mm",
            "fired": fired.get("vertical_lift", []),
        },
    ]
    names = {"FL": "Front left", "FR": "Front right", "RL": "Rear left", "RR": "Rear right"}
    for w in WHEELS:
        rows.append(
            {
                "indicator": f"{names[w]} wheel pressure on the track",
                "key": f"wheel_load_{w}",
                "value": a.wheel_loads[w],
                "unit": "N",
                "nominal": a.nominal_wheel_load[w],
                "change": a.wheel_load_change[w],
                "max": a.wheel_load_change_max[w],
                "limit": f"{limits.wheel_load_warning:.0%} / {limits.wheel_load_alarm:.0%}",
                "fired": fired.get(w, []),
            }
        )
    return rows


def _num(v: float | None, fmt: str) -> str:
    return "&ndash;" if v is None or not np.isfinite(v) else format(v, fmt)


def render_report(
    title: str,
    channels: Mapping[str, np.ndarray],
    assessment: Assessment,
    limits: SafetyLimits,
    crane: Mapping[str, Any],
    scenario: Mapping[str, Any] | None,
    figures: Mapping[str, bytes],
) -> str:
    """The report as one HTML string (figures inlined as base64 PNG; those present)."""
    a = assessment
    colour = _COLOURS[a.verdict.value]
    rows = []
    for r in _state_rows(a, limits):
        is_load = r["unit"] == "N"
        rows.append(
            f'<tr data-key="{r["key"]}" data-value="{r["value"]!r}">'
            f"<td>{html.escape(r['indicator'])}</td>"
            f"<td class=n>{_num(r['value'], ',.1f' if is_load else '.3f')} {r['unit']}</td>"
            f"<td class=n>{_num(r['nominal'], ',.1f') if is_load else '&ndash;'}</td>"
            f"<td class=n>{_num(r['change'], '+.1%') if is_load else '&ndash;'}</td>"
            f"<td class=n>{_num(r['max'], '.1%' if is_load else '.3f')}</td>"
            f"<td>{html.escape(r['limit'])}</td>"
            f"<td>{html.escape(', '.join(r['fired'])) or '&ndash;'}</td></tr>"
        )
    reasons = "".join(f"<li>{html.escape(r.message)}</li>" for r in a.reasons) or (
        "<li>no criterion fired</li>"
    )
    imgs = "".join(
        f'<figure id="{key}"><img alt="{html.escape(caption)}" '
        f'src="data:image/png;base64,{base64.b64encode(figures[key]).decode()}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        for key, caption in FIGURES
        if key in figures
    )
    provenance = crane.get("provenance", {})
    spec_rows = []
    for group, values in crane.items():
        if not isinstance(values, dict) or group == "provenance":
            continue
        for key, value in values.items():
            source = provenance.get(f"{group}.{key}", "")
            spec_rows.append(
                f"<tr><td>{group}.{key}</td><td>{html.escape(str(value))}</td>"
                f"<td>{html.escape(source)}</td></tr>"
            )
    worst = "" if a.time is None else f" at t = {a.time:.2f} s"
    t = np.asarray(channels["time"], dtype=float)
    span = f"{t.min():.2f} - {t.max():.2f} s, {t.size} samples" if t.size else "no samples"
    scen = html.escape(json.dumps(scenario, indent=2)) if scenario else "(from the service store)"
    return f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>{html.escape(title)}</title><style>
body{{font:14px/1.45 system-ui,sans-serif;margin:24px auto;max-width:1000px;color:#222}}
h1{{font-size:22px}} .verdict{{color:#fff;background:{colour};padding:4px 10px;border-radius:4px}}
table{{border-collapse:collapse;margin:8px 0 18px}} td,th{{border:1px solid #ccc;padding:3px 8px}}
td.n{{text-align:right;font-variant-numeric:tabular-nums}} figure{{margin:10px 0}}
img{{max-width:100%}} pre{{background:#f4f5f7;padding:8px;overflow:auto}} .small{{font-size:12px}}
</style></head><body>
<h1>{html.escape(title)}</h1>
<p>Verdict: <span class="verdict" id="verdict">{a.verdict.value}</span>{worst}. {span}.
Advisory only: cranesense is not a certified safety function.</p>
<ul id="reasons">{reasons}</ul>
<h2>State values at the worst moment (paper Table 5)</h2>
<table id="table5"><tr><th>indicator</th><th>state value</th><th>nominal [N]</th><th>change</th>
<th>max over run</th><th>limit</th><th>criteria fired</th></tr>{"".join(rows)}</table>
<h2>Figures (paper Figures 8-12)</h2>{imgs}
<h2>Crane</h2><table class="small"><tr><th>parameter [SI]</th><th>value</th><th>source</th></tr>
{"".join(spec_rows)}</table>
<h2>Scenario</h2><pre class="small">{scen}</pre>
</body></html>"""


def write_report(path: str | Path, document: str) -> Path:
    """Write atomically: a crash never leaves half a report."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            os.fchmod(fh.fileno(), 0o644)
            fh.write(document)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target
