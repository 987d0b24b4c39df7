"""Per-crane sessions: duplicates, reordering, late datagrams, wrap-around."""

from __future__ import annotations

from cranesense.stream.session import Session, sequence_ahead


def test_sequence_arithmetic_wraps():
    assert sequence_ahead(5, 3) == 2
    assert sequence_ahead(3, 5) == -2
    assert sequence_ahead(1, 2**32 - 2) == 3
    assert sequence_ahead(2**32 - 2, 1) == -3


def test_duplicates_and_late_datagrams():
    s = Session(1, window=8)
    for q in range(20):
        assert s.admit(q) is None
        s.apply(q, float(q), {"wind_speed": float(q)}, received=float(q))
    assert s.admit(19) == "duplicate"
    assert s.admit(11) == "duplicate"
    assert s.admit(2) == "late"  # more than a window behind the newest (19)


def test_reordered_sample_is_accepted_but_does_not_overwrite_newer_values():
    s = Session(1)
    for q, v in ((1, 1.0), (3, 3.0)):
        assert s.admit(q) is None
        s.apply(q, float(q), {"wind_speed": v}, received=float(q))
    assert s.admit(2) is None
    assert s.apply(2, 2.0, {"wind_speed": 2.0}, received=4.0) is False
    assert s.values["wind_speed"] == 3.0 and s.newest == 3
    assert s.age(5.0) == 1.0


def test_accepts_across_the_wrap():
    s = Session(1)
    for q in (2**32 - 2, 2**32 - 1, 0, 1):
        assert s.admit(q) is None
        assert s.apply(q, 0.0, {}, received=0.0)
    assert s.newest == 1
