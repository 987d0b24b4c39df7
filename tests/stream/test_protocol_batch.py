"""The batch decoder against the scalar one: the same messages and the same rejections."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cranesense.stream import protocol as p

KEY = b"shared secret for the crane network"


def datagrams(rng, n, key=None):
    """Valid samples of a few channel sets, a verdict, and every kind of malformed datagram."""
    sets = [
        [c.name for c in p.CHANNELS],
        [c.name for c in p.CHANNELS[:18]],
        ["wind_speed", "rope_tension"],
        ["theta", "phi"],  # same length as the one above, another mask
    ]
    out = []
    for i in range(n):
        names = sets[i % len(sets)]
        values = {
            name: float(rng.uniform(p.CHANNEL_BY_NAME[name].low, p.CHANNEL_BY_NAME[name].high))
            for name in names
        }
        msg = p.Sample(int(rng.integers(1, 2**32)), i, 1_765_000_000 + i / 100.0, values)
        out.append(p.encode_sample(msg, key))
    good = out[0]
    end = len(good) - 4 - (p.TAG_SIZE if key else 0)
    bad_crc = bytearray(good)
    bad_crc[end - 1] ^= 0xFF
    out_of_range = p.frame_sample(
        1, 1, 1.0, struct.pack("<If", 1 << 13, 0.9), key
    )  # lateral offset 0.9 m
    nan = p.frame_sample(1, 2, 1.0, struct.pack("<If", 1 << 9, float("nan")), key)
    unknown = p.frame_sample(1, 3, 1.0, struct.pack("<If", 1 << 30, 1.0), key)
    short_payload = p.frame_sample(1, 4, 1.0, struct.pack("<I", 0b11), key)
    body = bytearray(good[:end])
    body[4] = 2  # version 2, CRC recomputed
    bad_version = bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))
    verdict = p.encode_verdict(
        p.VerdictMessage(
            5,
            9,
            2.0,
            p.Verdict.WARNING,
            ("wheel_load_warning",),
            3,
            {name: 1.0 for name in p.VERDICT_FIELDS},
        ),
        key,
    )
    other_key = p.encode_sample(p.Sample(1, 5, 1.0, {"theta": 0.1}), b"another key")
    untagged = p.encode_sample(p.Sample(1, 6, 1.0, {"theta": 0.1}))
    out += [
        bytes(bad_crc),
        out_of_range,
        nan,
        unknown,
        short_payload,
        bad_version,
        b"XXXX" + good[4:],
        good[:10],
        good + b"\0",
        b"\0" * (p.MAX_DATAGRAM + 1),
        verdict,
        other_key,
        untagged,
    ]
    order = rng.permutation(len(out))
    return [out[i] for i in order]


@pytest.fixture(params=[1, p.BATCH_MIN])
def batch_min(request, monkeypatch):
    """Every group through the array path (1), and the service's threshold."""
    monkeypatch.setattr(p, "BATCH_MIN", request.param)
    return request.param


@pytest.mark.parametrize("key", [None, KEY])
def test_batch_decodes_as_the_scalar_decoder(key, batch_min):
    data = datagrams(np.random.default_rng(3), 120, key)
    batch = p.decode_batch(data, key)
    scalar = [p.decode(d, key) for d in data]
    assert batch == scalar
    accepted = [m for m in batch if isinstance(m, p.Sample)]
    reasons = {m.reason for m in batch if isinstance(m, p.Rejected)}
    assert len(accepted) >= 120  # every valid sample (a key-less one too when no key is asked)
    assert {p.Reason.BAD_CRC, p.Reason.OUT_OF_RANGE, p.Reason.NON_FINITE} <= reasons
    assert {p.Reason.UNKNOWN_CHANNEL, p.Reason.BAD_VERSION, p.Reason.BAD_MAGIC} <= reasons
    assert any(isinstance(m, p.VerdictMessage) for m in batch)


def test_batch_round_trip_keeps_values_exactly_as_float32(batch_min):
    values = {c.name: 0.5 * (c.low + c.high) + 0.1 for c in p.CHANNELS}
    data = [p.encode_sample(p.Sample(7, k, 100.0 + k * 0.01, values)) for k in range(40)]
    out = p.decode_batch(data)
    for k, m in enumerate(out):
        assert isinstance(m, p.Sample)
        assert (m.crane_id, m.sequence, m.timestamp) == (7, k, 100.0 + k * 0.01)
        assert m.values == {n: float(np.float32(v)) for n, v in values.items()}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=200), max_size=8))
def test_arbitrary_bytes_are_judged_as_the_scalar_decoder_judges_them(blobs):
    # every group through the array path (the fixture cannot wrap a hypothesis test)
    old, p.BATCH_MIN = p.BATCH_MIN, 1
    try:
        assert p.decode_batch(blobs) == [p.decode(b) for b in blobs]
    finally:
        p.BATCH_MIN = old
