"""The ``cranesense`` console script: ``cranesense.cli.main:app``."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import typer
from rich.markup import escape
from typer._click.core import Command
from typer._click.exceptions import ClickException, UsageError  # typer 0.29 vendors click
from typer.core import TyperGroup

from cranesense.cli import (
    advise,
    assess,
    demo,
    emulate,
    envelope,
    evaluate,
    report,
    scenarios,
    serve,
    simulate,
    stability,
    train,
    users,
)
from cranesense.cli import doe as doe_cli
from cranesense.cli import fusion_eval as fusion_eval_cli
from cranesense.cli import store as store_cli
from cranesense.cli._common import USAGE_ERROR, print_error

PATH_MISTAKES = (IsADirectoryError, NotADirectoryError, FileExistsError, PermissionError)
"""Errors that a command's file or folder argument causes, shown as one line."""


class OneLineErrors(TyperGroup):
    """Typer's command group, with usage errors as one ``error:`` line (exit code 2).

    Bare ``cranesense`` shows the help.
    """

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        args = list(sys.argv[1:] if args is None else args) or ["--help"]
        _literal_help(self)
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, False, **extra)
        except UsageError as exc:
            ctx = exc.ctx
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            print_error(f"{exc.format_message()}{hint}")
            sys.exit(USAGE_ERROR)
        except ClickException as exc:
            print_error(exc.format_message())
            sys.exit(exc.exit_code)
        except typer.Abort:
            print_error("aborted")
            sys.exit(1)
        except PATH_MISTAKES as exc:
            # an output path the user named: a folder where a file goes, a file where a folder
            # goes, or one not writable (the target, not the temporary file beside it)
            why = "exists and is not a folder" if isinstance(exc, FileExistsError) else exc.strerror
            print_error(f"{exc.filename2 or exc.filename}: {why}")
            sys.exit(USAGE_ERROR)
        sys.exit(rv if isinstance(rv, int) else 0)


def _literal_help(command: Command) -> None:
    """Escape Rich markup in the help of ``command`` and all below it, once.

    Typer reads help as Rich markup, which takes the units in brackets ("[m/s]", "[s]") for
    style tags and drops them.
    """
    if getattr(command, "_literal", False):
        return
    command._literal = True  # type: ignore[attr-defined]
    for attr in ("help", "short_help"):
        if getattr(command, attr, None):
            setattr(command, attr, escape(getattr(command, attr)))
    for param in command.params:
        if getattr(param, "help", None):
            param.help = escape(param.help)  # type: ignore[attr-defined]
    for sub in getattr(command, "commands", {}).values():
        _literal_help(sub)


app = typer.Typer(
    name="cranesense",
    cls=OneLineErrors,
    help="Operational safety of hydropower gantry cranes: simulate, assess, plot. "
    "Verdicts are advisory; cranesense is not a certified safety function.",
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("scenarios")(scenarios.scenarios)
app.command("simulate")(simulate.simulate)
app.command("assess")(assess.assess)
app.command("demo")(demo.demo)
app.command("envelope")(envelope.envelope)
app.command("advise")(advise.advise)
app.command("stability")(stability.stability)
app.command("serve")(serve.serve)
app.command("emulate")(emulate.emulate)
app.command("report")(report.report)
app.command("train")(train.train)
app.command("evaluate")(evaluate.evaluate)
app.command("doe")(doe_cli.doe)
app.command("doe-report")(doe_cli.doe_report)
app.command("fusion-eval")(fusion_eval_cli.fusion_eval)
app.add_typer(users.app, name="users")
app.add_typer(store_cli.app, name="store")

if __name__ == "__main__":  # pragma: no cover
    app()
