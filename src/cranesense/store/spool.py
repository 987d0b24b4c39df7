"""The local spool: batches of rows kept in a SQLite file while the fleet database is away.

One spool row is one batch of one table, JSON-encoded, in arrival order; the writer appends
batches while the database is unreachable (and while older batches still wait, so that the
order holds) and deletes them only after the database has committed them. A crash between the
two re-sends a batch, which the database's natural keys turn into nothing. The file is locked
for one process: two services must not drain one spool.
"""

from __future__ import annotations

import fcntl
import json
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cranesense.store.database import EventRow, SampleRow, StoreError, VerdictRow

_DECODE = {
    "samples": lambda r: SampleRow(*r),
    "verdicts": lambda r: VerdictRow(r[0], r[1], r[2], tuple(r[3]), r[4], r[5], tuple(r[6])),
    "events": lambda r: EventRow(*r),
}


class Spool:
    """A bounded first-in first-out store of row batches in a SQLite file.

    Parameters
    ----------
    path
        The spool file; created if missing, its batches kept if present (a restart drains them).
    limit
        Most rows held; :meth:`append` refuses a batch that would go over it.
    """

    def __init__(self, path: str | Path, limit: int = 5_000_000) -> None:
        self.path = Path(path)
        self.limit = limit
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._lock = open(self.path.with_name(self.path.name + ".lock"), "a")
        except OSError as exc:
            raise StoreError(f"spool {self.path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            raise StoreError(f"spool {self.path} is in use by another process") from None
        try:
            self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute(
                "CREATE TABLE IF NOT EXISTS spool (id INTEGER PRIMARY KEY AUTOINCREMENT, "
                "kind TEXT NOT NULL, n INTEGER NOT NULL, rows TEXT NOT NULL)"
            )
            self.rows = self._db.execute("SELECT COALESCE(SUM(n), 0) FROM spool").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            self._lock.close()
            raise StoreError(f"spool {self.path}: not a usable spool ({exc})") from None

    def append(self, batch: dict[str, Sequence[Any]]) -> bool:
        """Keep a batch (rows per table) unless it would overfill the spool; whether it was kept."""
        n = sum(len(rows) for rows in batch.values())
        if not n:
            return True
        if self.rows + n > self.limit:
            return False
        self._db.execute("BEGIN")
        self._db.executemany(
            "INSERT INTO spool (kind, n, rows) VALUES (?, ?, ?)",
            [(kind, len(rows), json.dumps(rows)) for kind, rows in batch.items() if rows],
        )
        self._db.execute("COMMIT")
        self.rows += n
        return True

    def oldest(self, max_rows: int) -> tuple[int, dict[str, list[Any]]]:
        """The oldest batches, about ``max_rows`` rows: the last id taken and rows per table."""
        out: dict[str, list[Any]] = {"samples": [], "verdicts": [], "events": []}
        last, taken = 0, 0
        cursor = self._db.execute("SELECT id, kind, n, rows FROM spool ORDER BY id")
        for rid, kind, n, rows in cursor:
            if taken and taken + n > max_rows:
                break
            decode = _DECODE[kind]
            out[kind] += [decode(r) for r in json.loads(rows)]
            last, taken = rid, taken + n
        cursor.close()
        return last, out

    def remove_through(self, last: int, n: int) -> None:
        """Forget the batches up to id ``last``, ``n`` rows (the database has committed them)."""
        self._db.execute("DELETE FROM spool WHERE id <= ?", (last,))
        self.rows -= n

    def close(self) -> None:
        self._db.close()
        self._lock.close()
