"""What every command shares: the one-line error exit and the consoles."""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from typing import NoReturn

import typer
from rich.console import Console

from cranesense.physics.simulation import SimulationError
from cranesense.spec import SpecError
from cranesense.store import RunFileError

USAGE_ERROR = 2
"""Exit code of a user mistake (bad file, unknown name): the same as a usage error."""
RUN_FAILED = 1
"""Exit code of a run that could not finish (the integration diverged)."""


def print_error(message: str) -> None:
    """Print ``error: <message>`` on stderr as exactly one line."""
    line = re.sub(r"\s*\n\s*", "; ", str(message).strip())
    typer.echo(f"error: {line}", err=True)


def fail(message: str, code: int = USAGE_ERROR) -> NoReturn:
    """Print ``error: <message>`` as one line on stderr and exit with `code`."""
    print_error(message)
    raise typer.Exit(code)


@contextmanager
def user_errors() -> Iterator[None]:
    """Turn the errors a user can cause into :func:`fail` (no traceback)."""
    try:
        yield
    except (SpecError, RunFileError) as exc:
        fail(str(exc))
    except SimulationError as exc:
        fail(str(exc), RUN_FAILED)


def console() -> Console:
    """A console on stdout; 120 columns wide when stdout is not a terminal."""
    out = Console(highlight=False)
    if not out.is_terminal:
        out = Console(highlight=False, width=120)
    return out


def err_console() -> Console:
    """A console on stderr (progress bars)."""
    return Console(stderr=True, highlight=False)
