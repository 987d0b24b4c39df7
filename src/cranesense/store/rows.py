"""The store's rows, and the blocks they travel and are inserted in.

A service makes tens of thousands of rows a second, each with its values in a dict. Laid out
for SQL one by one in the writer (a tuple per row, a lookup per column), pickled with a dict
per row to the writer's process and rebuilt there, they cost the writer more than inserting
them. A :class:`Block` is one table's rows that share their value columns, each row a flat
tuple: the table's fixed fields (:data:`SAMPLE_FIELDS`, :data:`VERDICT_FIELDS`), then the
values in the block's column order. Blocks are made once, where the rows are made; they pickle
without a dict per row and go into the database by one statement each, with no Python per
row. A crane's sensors run at their own rates, so its datagrams carry a few channel sets, and
its samples fall into as many blocks.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple


# rows are named tuples: the service makes thousands a second, at a third of a frozen
# dataclass's cost; the empty defaults are shared and never written to
class SampleRow(NamedTuple):
    source: int
    sequence: int
    sensor_time: float
    received_time: float
    values: Mapping[str, float]


class VerdictRow(NamedTuple):
    source: int
    time: float
    verdict: str
    criteria: Sequence[str] = ()
    model_version: int = 0
    values: Mapping[str, float] = {}
    reasons: Sequence[str] = ()


class EventRow(NamedTuple):
    time: float
    source: int | None
    kind: str
    detail: Mapping[str, Any] = {}


SAMPLE_FIELDS = ("source", "sequence", "sensor_time", "received_time")
"""The fixed fields that open a sample block's row."""
VERDICT_FIELDS = ("source", "time", "verdict", "criteria", "model_version", "reasons")
"""The fixed fields that open a verdict block's row: criteria joined by commas, reasons as
their JSON list (the columns they are stored in)."""


class Block(NamedTuple):
    """Rows of one table with the same value columns: ``(*fixed fields, *values)`` each."""

    columns: tuple[str, ...]
    rows: list[tuple]


def latest_per_source(rows: Sequence[VerdictRow]) -> list[VerdictRow]:
    """The newest verdict of every source in ``rows`` (for ``crane_state``)."""
    latest: dict[int, VerdictRow] = {}
    for r in rows:
        held = latest.get(r.source)
        if held is None or r.time >= held.time:
            latest[r.source] = r
    return list(latest.values())


def sample_blocks(rows: Iterable[SampleRow]) -> list[Block]:
    """``rows`` as blocks, each row's values in its block's column order; a block's rows
    keep their order."""
    groups: dict[tuple[str, ...], list[tuple]] = {}
    for source, sequence, sensor_time, received_time, values in rows:
        key = tuple(values)
        group = groups.get(key)
        if group is None:
            group = groups[key] = []
        group.append((source, sequence, sensor_time, received_time, *values.values()))
    return [Block(k, v) for k, v in groups.items()]


@functools.lru_cache(maxsize=4096)
def _reasons_json(reasons: tuple[str, ...]) -> str:
    # a crane gives the same reasons verdict after verdict while a condition lasts
    return json.dumps(list(reasons))


def verdict_blocks(rows: Iterable[VerdictRow]) -> list[Block]:
    """``rows`` as blocks (:data:`VERDICT_FIELDS`, then the values); a block's rows keep
    their order."""
    groups: dict[tuple[str, ...], list[tuple]] = {}
    for source, time, verdict, criteria, version, values, reasons in rows:
        key = tuple(values)
        group = groups.get(key)
        if group is None:
            group = groups[key] = []
        group.append(
            (
                source,
                time,
                verdict,
                ",".join(criteria),
                version,
                _reasons_json(tuple(reasons)) if reasons else "[]",
                *values.values(),
            )
        )
    return [Block(k, v) for k, v in groups.items()]


def sample_rows(blocks: Iterable[Block]) -> list[SampleRow]:
    """The rows of sample ``blocks``, block after block (for a store without blocks)."""
    n = len(SAMPLE_FIELDS)
    return [
        SampleRow(*r[:n], dict(zip(columns, r[n:], strict=True)))
        for columns, rows in blocks
        for r in rows
    ]


def verdict_rows(blocks: Iterable[Block]) -> list[VerdictRow]:
    """The rows of verdict ``blocks``, block after block."""
    n = len(VERDICT_FIELDS)
    return [
        VerdictRow(
            source,
            time,
            verdict,
            tuple(criteria.split(",")) if criteria else (),
            version,
            dict(zip(columns, r[n:], strict=True)),
            tuple(json.loads(reasons)),
        )
        for columns, rows in blocks
        for r in rows
        for source, time, verdict, criteria, version, reasons in (r[:n],)
    ]


BLOCKS = {"samples": sample_blocks, "verdicts": verdict_blocks}
"""The block maker of each table stored in blocks."""
ROWS_OF_BLOCKS = {"samples": sample_rows, "verdicts": verdict_rows}
"""The inverse of :data:`BLOCKS`."""
