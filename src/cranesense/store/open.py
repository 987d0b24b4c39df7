"""``--db`` for every command: a SQLite file, or a ``postgresql://`` URL of the fleet database."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from cranesense.store.database import SQLiteStore, StoreError, check_station
from cranesense.store.postgres import PostgresStore, is_postgres_url

Store = SQLiteStore | PostgresStore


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
    without migrating it (a SQLite file is migrated as ever).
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
    return SQLiteStore(db, sample_columns, verdict_columns, station=station)
