"""``--db`` for every command: a SQLite file, or a ``postgresql://`` URL of the fleet database."""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Sequence
from pathlib import Path

from cranesense.store.database import SQLiteStore, StoreError, check_station
from cranesense.store.postgres import PostgresStore, is_postgres_url

Store = SQLiteStore | PostgresStore


def _check_holds_store(path: Path) -> None:
    """A :class:`StoreError` for a file that is no SQLite database or holds no store."""
    try:
        with contextlib.closing(
            sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        ) as con:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
    except sqlite3.OperationalError:  # cannot read it so (e.g. missing, or WAL without -shm)
        return  # opening it as a store says what is wrong
    except sqlite3.DatabaseError:
        raise StoreError(f"--db {path}: not a SQLite database") from None
    if not {"samples", "verdicts"} <= tables:
        raise StoreError(f"--db {path}: not a cranesense database (no samples and verdicts tables)")


def open_store(
    db: str | Path,
    sample_columns: Sequence[str] = (),
    verdict_columns: Sequence[str] = (),
    station: str | None = None,
    spool: str | Path | None = None,
    password_file: str | Path | None = None,
    readonly: bool = False,
) -> Store:
    """The store ``db`` names; :class:`StoreError` (one line) for what is wrong with it.

    ``spool`` and ``password_file`` apply to PostgreSQL only; ``readonly`` opens PostgreSQL
    without migrating it, and refuses a SQLite file that holds no store rather than writing the
    tables into it (a store's file is migrated as ever).
    """
    try:
        if station is not None:
            check_station(station)
    except ValueError as exc:
        raise StoreError(f"--station: {exc}") from None
    if is_postgres_url(str(db)):
        return PostgresStore(
            str(db),
            sample_columns,
            verdict_columns,
            station=station,
            spool=None if readonly else spool,
            password_file=password_file,
            readonly=readonly,
        )
    if "://" in str(db):
        raise StoreError(f"--db {db}: give a SQLite file or postgresql://USER@HOST:PORT/DB")
    if password_file is not None:
        raise StoreError("--db-password-file is for a postgresql:// --db")
    if readonly:
        _check_holds_store(Path(db))
    return SQLiteStore(db, sample_columns, verdict_columns, station=station)
