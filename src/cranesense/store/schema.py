"""The store's schema: one versioned migration history for SQLite and PostgreSQL.

Step ``i`` takes a database from version ``i`` to ``i + 1`` on either backend; the two
dialects differ in types and in what PostgreSQL adds for a fleet (time partitions, the natural
keys that make writes idempotent), never in tables or columns. SQLite keeps its version in
``PRAGMA user_version``, PostgreSQL in the one-row table ``cranesense_schema``.

Natural keys (unique indexes on PostgreSQL, where many stations and re-sent spools meet; a
station's SQLite file, written once by one service, keeps only its time indexes so that its
writer stays as cheap as before):

- samples: ``(station, source, sensor_time, sequence)``: the sensor's time makes a wrapped or
  restarted sequence number a new row, and it is the partition key;
- verdicts: ``(station, source, time)``;
- events: ``(station, time, kind, source)``.

``crane_state`` holds every crane's latest stored verdict (the fleet view reads it, not the
verdict history).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

Dialect = Literal["sqlite", "postgres"]

SCHEMA_VERSION = 3

PARTITIONED = {"samples": "sensor_time", "verdicts": "time"}
"""PostgreSQL tables partitioned by range of their time column (seconds since the epoch)."""

PARTITION_SPAN = 86400.0
"""One partition per UTC day [s]."""

_TYPES = {
    "sqlite": {"real": "REAL", "int": "INTEGER", "text": "TEXT"},
    "postgres": {"real": "DOUBLE PRECISION", "int": "BIGINT", "text": "TEXT"},
}


def migrations(
    dialect: Dialect, sample_columns: Sequence[str] = (), verdict_columns: Sequence[str] = ()
) -> list[list[str]]:
    """Schema steps for ``dialect``; the value columns are created with the first step."""
    t = _TYPES[dialect]
    real, integer, text = t["real"], t["int"], t["text"]
    pg = dialect == "postgres"
    samples = "".join(f', "{c}" {real}' for c in sample_columns)
    verdicts = "".join(f', "{c}" {real}' for c in verdict_columns)

    def by_time(column: str) -> str:
        return f" PARTITION BY RANGE ({column})" if pg else ""

    return [
        [
            f"CREATE TABLE samples (source {integer} NOT NULL, sequence {integer} NOT NULL, "
            f"sensor_time {real} NOT NULL, received_time {real} NOT NULL{samples})"
            + by_time("sensor_time"),
            "CREATE INDEX samples_source_time ON samples (source, sensor_time)",
            f"CREATE TABLE verdicts (source {integer} NOT NULL, time {real} NOT NULL, "
            f"verdict {text} NOT NULL, criteria {text} NOT NULL, "
            f"model_version {integer} NOT NULL{verdicts})" + by_time("time"),
            "CREATE INDEX verdicts_source_time ON verdicts (source, time)",
            f"CREATE TABLE events (time {real} NOT NULL, source {integer}, kind {text} NOT NULL, "
            f"detail {text} NOT NULL)",
        ],
        # version 2: the verdict's reasons in words
        [f"ALTER TABLE verdicts ADD COLUMN reasons {text} NOT NULL DEFAULT '[]'"],
        # version 3: many stations in one database; the natural keys; every crane's latest verdict
        [
            *(
                f"ALTER TABLE {table} ADD COLUMN station {text} NOT NULL DEFAULT ''"
                for table in ("samples", "verdicts", "events")
            ),
            *(
                [
                    "CREATE UNIQUE INDEX samples_key ON samples "
                    "(station, source, sensor_time, sequence)",
                    "CREATE UNIQUE INDEX verdicts_key ON verdicts (station, source, time)",
                    "CREATE UNIQUE INDEX events_key ON events (station, time, kind, source) "
                    "NULLS NOT DISTINCT",
                ]
                if pg
                else []
            ),
            f"CREATE TABLE crane_state (station {text} NOT NULL, source {integer} NOT NULL, "
            f"time {real} NOT NULL, verdict {text} NOT NULL, criteria {text} NOT NULL, "
            f"reasons {text} NOT NULL, model_version {integer} NOT NULL, "
            "PRIMARY KEY (station, source))",
        ],
    ]


def partition_name(table: str, day: int) -> str:
    """Name of the partition of ``table`` holding UTC day number ``day`` since the epoch."""
    return f"{table}_d{day}"
