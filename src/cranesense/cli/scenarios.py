"""``cranesense scenarios``: the built-in scenarios."""

from __future__ import annotations

from rich.table import Table
from rich.text import Text

from cranesense.cli._common import console
from cranesense.spec import SpecError, load_scenario, scenario_names


def scenarios() -> None:
    """List the built-in scenarios with their descriptions."""
    table = Table(title="built-in scenarios")
    table.add_column("name", style="bold", no_wrap=True)
    table.add_column(Text("duration [s]"), justify="right")
    table.add_column("description")
    for name in scenario_names():
        try:
            sc = load_scenario(name)
        except SpecError as exc:
            table.add_row(Text(name), "", Text(f"(cannot be loaded: {exc})"), style="red")
            continue
        table.add_row(Text(name), f"{sc.duration:g}", Text(sc.description))
    console().print(table)
