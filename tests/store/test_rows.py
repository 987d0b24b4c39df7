"""The blocks rows travel and are inserted in: a lossless layout of the store's rows."""

from __future__ import annotations

import pickle

import pytest

from cranesense.store.database import EventRow
from cranesense.store.process import decode_rows, encode_rows
from cranesense.store.rows import (
    SAMPLE_FIELDS,
    VERDICT_FIELDS,
    SampleRow,
    VerdictRow,
    sample_blocks,
    sample_rows,
    verdict_blocks,
    verdict_rows,
)


def _samples() -> list[SampleRow]:
    sets = [("theta", "phi"), ("theta", "phi", "trolley_torque"), ("wind_speed",), ()]
    return [
        SampleRow(
            i % 3, i, 0.01 * i, 0.01 * i + 1e-3, {c: i + k for k, c in enumerate(sets[i % 4])}
        )
        for i in range(40)
    ]


def _verdicts() -> list[VerdictRow]:
    return [
        VerdictRow(
            i % 2,
            0.02 * i,
            ("SAFE", "WARNING", "DANGER")[i % 3],
            ("gust", "brake_margin") if i % 3 else (),
            i // 10,
            {"wheel_load_FL": 1e5 - i, "data_age": None} if i % 4 else {"wheel_load_FL": 0.0},
            (f"gust {i} m/s", "brake") if i % 3 == 2 else (),
        )
        for i in range(30)
    ]


def _by_set(rows, values):
    # blocks keep the rows of one channel set in order; sets follow each other
    out: dict[tuple, list] = {}
    for r in rows:
        out.setdefault(tuple(getattr(r, values)), []).append(r)
    return [r for group in out.values() for r in group]


def test_samples_come_back_from_their_blocks_as_they_went_in():
    rows = _samples()
    blocks = sample_blocks(rows)
    assert len(blocks) == 4
    for columns, block in blocks:
        assert all(len(r) == len(SAMPLE_FIELDS) + len(columns) for r in block)
    assert sample_rows(blocks) == _by_set(rows, "values")


def test_verdicts_come_back_from_their_blocks_with_their_criteria_and_reasons():
    rows = _verdicts()
    blocks = verdict_blocks(rows)
    assert all(len(r) == len(VERDICT_FIELDS) + len(b.columns) for b in blocks for r in b.rows)
    back = verdict_rows(blocks)
    assert back == _by_set(rows, "values")
    by_time = {r.time: r for r in back}
    assert by_time[0.04].reasons == ("gust 2 m/s", "brake")
    assert by_time[0.02].criteria == ("gust", "brake_margin") and by_time[0.0].criteria == ()


def test_reasons_given_as_a_list_are_stored_like_a_tuple():
    a = verdict_blocks([VerdictRow(1, 0.0, "DANGER", ["lift_off"], 1, {}, ["RR wheel lifted"])])
    b = verdict_blocks([VerdictRow(1, 0.0, "DANGER", ("lift_off",), 1, {}, ("RR wheel lifted",))])
    assert a == b and a[0].rows[0][3:6] == ("lift_off", 1, '["RR wheel lifted"]')


def test_the_writers_message_round_trips_every_table():
    samples, verdicts = _samples(), _verdicts()
    for table, rows, values in (("samples", samples, "values"), ("verdicts", verdicts, "values")):
        kind, payload = pickle.loads(encode_rows(table, rows))
        assert kind == table
        assert decode_rows(kind, payload) == _by_set(rows, values)
    events = [EventRow(1.0, 2, "stale", {"age": 0.5}), EventRow(2.0, None, "swap", {})]
    assert decode_rows(*pickle.loads(encode_rows("events", events))) == events


def test_the_writers_message_names_only_its_tables():
    with pytest.raises(ValueError, match="no table 'sample'"):
        encode_rows("sample", _samples())
