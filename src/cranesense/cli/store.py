"""``cranesense store``: copy a station's SQLite file into the fleet database; prune old rows."""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Annotated

import typer

from cranesense.cli._common import console, fail
from cranesense.store.database import StoreError
from cranesense.store.open import open_store
from cranesense.store.postgres import is_postgres_url

app = typer.Typer(help="The stored history: copy a station's file to the fleet; prune.")

_UNITS = {"s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0, "w": 604800.0}
_AGE = re.compile(r"^(\d+(?:\.\d+)?)([smhdw])$")


def parse_age(text: str) -> float:
    """``90d``, ``12h``, ``30m``, ``45s``, ``2w`` in seconds; ValueError otherwise."""
    match = _AGE.match(text.strip())
    if not match:
        raise ValueError(f"{text!r} is not an age such as 90d, 12h, 30m, 2w")
    return float(match.group(1)) * _UNITS[match.group(2)]


@app.command("copy")
def copy(
    source: Annotated[Path, typer.Argument(metavar="FROM.db", help="A station's SQLite file.")],
    target: Annotated[str, typer.Argument(metavar="postgresql://USER@HOST:PORT/DB")],
    station: Annotated[
        str | None,
        typer.Option("--station", help="Station of the rows stored without one (older files)."),
    ] = None,
    db_password_file: Annotated[
        Path | None, typer.Option("--db-password-file", help="A file holding the password.")
    ] = None,
) -> None:
    """Copy a station's SQLite file into the fleet database; copying again adds nothing."""
    from cranesense.store.copy import copy_sqlite

    if not is_postgres_url(target):
        fail(f"{target}: give the fleet database as postgresql://USER@HOST:PORT/DB")
    try:
        sent = copy_sqlite(source, target, station, db_password_file)
    except (StoreError, ValueError) as exc:
        fail(str(exc))
    out = console()
    for name, n in sent.items():
        out.print(
            f"station {name}: {n['samples']} samples, {n['verdicts']} verdicts, "
            f"{n['events']} events copied (rows already there are kept once)",
            markup=False,
        )


@app.command("prune")
def prune(
    db: Annotated[str, typer.Option("--db", metavar="FILE|postgresql://USER@HOST:PORT/DB")],
    older_than: Annotated[
        str, typer.Option("--older-than", metavar="AGE", help="e.g. 90d, 12h, 2w.")
    ],
    db_password_file: Annotated[
        Path | None, typer.Option("--db-password-file", help="A file holding the password.")
    ] = None,
) -> None:
    """Delete the rows older than AGE (PostgreSQL drops whole daily partitions)."""
    try:
        age = parse_age(older_than)
    except ValueError as exc:
        fail(f"--older-than: {exc}")
    if age <= 0.0:
        fail(f"--older-than {older_than}: must be longer than zero (0 would delete every row)")
    if age > time.time():
        fail(f"--older-than {older_than}: reaches back before 1970, where no row can be")
    if not is_postgres_url(db) and not Path(db).is_file():
        fail(f"--db {db}: no such database")
    before = time.time() - age
    try:
        store = open_store(db, password_file=db_password_file)
        try:
            gone = store.prune(before)
        finally:
            store.close()
    except StoreError as exc:
        fail(str(exc))
    console().print(
        f"pruned rows before {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(before))} UTC: "
        + ", ".join(f"{n} {table}" for table, n in gone.items()),
        markup=False,
    )
