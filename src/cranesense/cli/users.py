"""``cranesense users add``: OPC UA users with salted password hashes."""

from __future__ import annotations

import getpass
import sys
from pathlib import Path
from typing import Annotated

import typer

from cranesense.cli._common import console, fail
from cranesense.interfaces.users import UsersError, add_user

app = typer.Typer(help="Users of the OPC UA server (salted scrypt password hashes).")


@app.command("add")
def add(
    name: Annotated[str, typer.Argument(help="User name (letters, digits, _ . @ -).")],
    file: Annotated[Path, typer.Option("--file", metavar="USERS", help="The users file.")],
) -> None:
    """Add a user, or set a user's password: the password is read from standard input."""
    if sys.stdin.isatty():
        password = getpass.getpass(f"password for {name}: ")
        if getpass.getpass("again: ") != password:
            fail("the two passwords differ")
    else:
        password = sys.stdin.readline().rstrip("\r\n")
    try:
        new = add_user(file, name, password)
    except (UsersError, OSError) as exc:
        fail(f"--file {file}: {exc}" if isinstance(exc, OSError) else str(exc))
    console().print(
        f"{'added' if new else 'changed the password of'} {name} in {file}", markup=False
    )
