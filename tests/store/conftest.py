"""The real PostgreSQL server of the store tests: one per session, a fresh database per test."""

from __future__ import annotations

import itertools

import pytest

from tests.pgserver import PostgresServer

_names = itertools.count()


@pytest.fixture(scope="session")
def pg_server():
    server = PostgresServer()
    server.start()
    yield server
    server.destroy()


@pytest.fixture
def pg_url(pg_server, tmp_path, monkeypatch) -> str:
    """A new empty database on the session's server; PGPASSFILE holds its password."""
    monkeypatch.setenv("PGPASSFILE", str(pg_server.passfile(tmp_path)))
    return pg_server.create_database(f"t{next(_names)}")
