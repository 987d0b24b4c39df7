"""The verdict table (after the paper's Table 5), shared by ``assess`` and ``demo``."""

from __future__ import annotations

import math

from rich.console import Console, Group
from rich.table import Table
from rich.text import Text

from cranesense.safety import Assessment, Reason, Verdict
from cranesense.spec import WHEELS, SafetyLimits

VERDICT_STYLE = {
    Verdict.SAFE: "bold green",
    Verdict.WARNING: "bold yellow",
    Verdict.DANGER: "bold red",
    Verdict.UNKNOWN: "bold magenta",
}
ADVISORY = "Verdicts are advisory; cranesense is not a certified safety function."


def _fmt(x: float | None, spec: str, scale: float = 1.0) -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    return format(x * scale, spec)


def _fired(reasons: list[Reason]) -> Text:
    text = Text()
    for k, r in enumerate(reasons):
        if k:
            text.append(", ")
        text.append(r.criterion, style=VERDICT_STYLE[r.verdict].replace("bold ", ""))
    return text if reasons else Text("—", style="dim")


def assessment_table(a: Assessment, limits: SafetyLimits, title: str = "") -> Table:
    """Indicators at the worst moment, nominal, change, run extreme, limit, fired criteria.

    Parameters
    ----------
    a : Assessment
        From :func:`cranesense.safety.assess_frame`.
    limits : SafetyLimits
        The limits it was assessed against.
    title : str
        Table title.

    Returns
    -------
    Table
        One row per indicator: lateral offset [mm], vertical lift [mm], each wheel load [N].
    """
    when = "" if a.time is None else f"worst moment: t = {_fmt(a.time, '.2f')} s"
    heading = "  ".join(part for part in (title, when) if part)
    table = Table(title=Text(heading) if heading else None, title_justify="left")
    table.add_column("indicator", no_wrap=True)
    table.add_column("at worst moment", justify="right")
    table.add_column("nominal", justify="right")
    table.add_column("change", justify="right")
    table.add_column("max over run", justify="right")
    table.add_column("limit", justify="right")
    table.add_column("criteria fired", no_wrap=True)

    by_wheel: dict[str | None, list[Reason]] = {}
    for r in a.reasons:
        by_wheel.setdefault(r.wheel, []).append(r)
    general = by_wheel.get(None, [])
    table.add_row(
        Text("lateral offset [mm]"),
        _fmt(a.lateral_offset, "+.2f", 1e3),
        "0",
        "—",
        _fmt(a.lateral_offset_max, ".2f", 1e3),
        f"±{limits.lateral_offset_limit * 1e3:g}",
        _fired([r for r in general if r.criterion == "lateral_offset"]),
    )
    table.add_row(
        Text("vertical lift [mm]"),
        _fmt(a.vertical_lift, "+.4f", 1e3),
        "0",
        "—",
        _fmt(a.vertical_lift_max, ".4f", 1e3),
        f"{limits.vertical_lift_tolerance * 1e3:g}",
        _fired([r for r in general if r.criterion == "vertical_lift"]),
    )
    band = f"±{limits.wheel_load_warning * 100:g}% / ±{limits.wheel_load_alarm * 100:g}%"
    for w in WHEELS:
        table.add_row(
            Text(f"wheel load {w} [N]"),
            _fmt(a.wheel_loads[w], ",.0f"),
            _fmt(a.nominal_wheel_load[w], ",.0f"),
            _fmt(a.wheel_load_change[w], "+.1%"),
            _fmt(a.wheel_load_change_max[w], ".1%"),
            band,
            _fired(by_wheel.get(w, [])),
        )
    return table


def verdict_text(a: Assessment) -> Group:
    """The verdict line and one line per reason."""
    line = Text("verdict: ")
    line.append(a.verdict.value, style=VERDICT_STYLE[a.verdict])
    if a.time is not None and a.verdict is not Verdict.SAFE:
        line.append(f"  (worst moment t = {_fmt(a.time, '.2f')} s)")
    lines = [line]
    if not a.reasons:
        lines.append(Text("  no criterion fired", style="dim"))
    for r in a.reasons:
        item = Text("  - ")
        item.append(f"[{r.verdict.value}] ", style=VERDICT_STYLE[r.verdict])
        item.append(r.message)  # the message says when
        lines.append(item)
    return Group(*lines)


def print_assessment(out: Console, a: Assessment, limits: SafetyLimits, title: str) -> None:
    """Print the table, the verdict and its reasons, and the advisory note."""
    out.print(assessment_table(a, limits, title))
    out.print(verdict_text(a))
    out.print(Text(ADVISORY, style="dim"))
