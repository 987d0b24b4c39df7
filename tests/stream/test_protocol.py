"""The UDP datagram format: round trips, every rejection reason, and arbitrary bytes."""

from __future__ import annotations

import math
import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cranesense.stream import protocol as p

KEY = b"shared secret for the crane network"


def sample(**values: float) -> p.Sample:
    return p.Sample(crane_id=3, sequence=17, timestamp=1_765_000_000.25, values=values)


def test_sample_round_trip_every_channel():
    values = {c.name: 0.5 * (c.low + c.high) + 0.25 for c in p.CHANNELS}
    out = p.decode(p.encode_sample(sample(**values)))
    assert isinstance(out, p.Sample)
    assert (out.crane_id, out.sequence, out.timestamp) == (3, 17, 1_765_000_000.25)
    assert out.values.keys() == values.keys()
    for name, v in values.items():
        assert out.values[name] == pytest.approx(v, rel=1e-6)


def test_verdict_round_trip():
    msg = p.VerdictMessage(
        crane_id=9,
        sequence=5,
        timestamp=1.5,
        verdict=p.Verdict.DANGER,
        criteria=("wheel_load_alarm", "lift_off"),
        model_version=4,
        indicators={
            "wheel_load_RR": 0.0,
            "lateral_offset": 0.004,
            "data_age": 0.02,
            "max_trolley_torque": 6500.0,
        },
        flags=("stop_recommended", "wind_alarm"),
    )
    out = p.decode(p.encode_verdict(msg, KEY), KEY)
    assert isinstance(out, p.VerdictMessage)
    assert out.verdict is p.Verdict.DANGER and out.model_version == 4
    assert set(out.criteria) == {"wheel_load_alarm", "lift_off"}
    assert out.indicators["wheel_load_RR"] == 0.0
    assert out.indicators["lateral_offset"] == pytest.approx(0.004)
    assert math.isnan(out.indicators["wheel_load_FL"])
    assert out.indicators["max_trolley_torque"] == 6500.0
    assert set(out.flags) == {"stop_recommended", "wind_alarm"}


def test_largest_sample_fits_one_datagram():
    values = {c.name: c.low for c in p.CHANNELS}
    assert len(p.encode_sample(sample(**values), KEY)) <= p.MAX_DATAGRAM


def reframe(data: bytes, **changes: int) -> bytes:
    """Rewrite header fields and fix the CRC so only the intended fault remains."""
    fields = list(struct.unpack_from("<4sBBHIIqH", data))
    names = ["magic", "version", "type", "flags", "crane", "seq", "stamp", "length"]
    for key, value in changes.items():
        fields[names.index(key)] = value
    head = struct.pack("<4sBBHIIqH", *fields)
    body = head + data[p.HEADER_SIZE : -4]
    return body + struct.pack("<I", zlib.crc32(body))


@pytest.mark.parametrize(
    ("mangle", "reason"),
    [
        (lambda b: b[:10], p.Reason.TOO_SHORT),
        (lambda b: b + bytes(1500), p.Reason.TOO_LONG),
        (lambda b: b"XXXX" + b[4:], p.Reason.BAD_MAGIC),
        (lambda b: reframe(b, version=2), p.Reason.BAD_VERSION),
        (lambda b: reframe(b, type=7), p.Reason.BAD_TYPE),
        (lambda b: b[:-1], p.Reason.BAD_LENGTH),
        (lambda b: b[:-5] + bytes([b[-5] ^ 0x01]) + b[-4:], p.Reason.BAD_CRC),
    ],
)
def test_each_fault_has_its_reason(mangle, reason):
    good = p.encode_sample(sample(wind_speed=10.0, theta=0.1))
    out = p.decode(mangle(good))
    assert isinstance(out, p.Rejected) and out.reason is reason


def test_non_finite_and_out_of_range_values():
    nan = p.encode_sample(sample(wind_speed=float("nan")))
    assert p.decode(nan).reason is p.Reason.NON_FINITE
    far = p.encode_sample(sample(wind_speed=500.0))
    out = p.decode(far)
    assert out.reason is p.Reason.OUT_OF_RANGE and "wind_speed" in out.detail


def test_unknown_channel_bit():
    good = p.encode_sample(sample(wind_speed=10.0))
    payload = struct.pack("<If", 1 << 30, 1.0)
    forged = reframe(good[: p.HEADER_SIZE] + payload + good[-4:], length=len(payload))
    assert p.decode(forged).reason is p.Reason.UNKNOWN_CHANNEL


def test_hmac_accepts_valid_rejects_forged_and_missing():
    signed = p.encode_sample(sample(wind_speed=10.0), KEY)
    assert isinstance(p.decode(signed, KEY), p.Sample)
    assert p.decode(signed, b"another key").reason is p.Reason.BAD_HMAC
    tampered = bytearray(signed)
    tampered[-1] ^= 0x80
    assert p.decode(bytes(tampered), KEY).reason is p.Reason.BAD_HMAC
    unsigned = p.encode_sample(sample(wind_speed=10.0))
    assert p.decode(unsigned, KEY).reason is p.Reason.MISSING_HMAC
    truncated = signed[:-8]
    assert isinstance(p.decode(truncated, KEY), p.Rejected)


@settings(max_examples=3000, deadline=None)
@given(st.binary(max_size=1600))
def test_decoder_never_raises_on_arbitrary_bytes(data):
    out = p.decode(data, KEY)
    assert isinstance(out, p.Rejected | p.Sample | p.VerdictMessage)
    if isinstance(out, p.Rejected):
        assert isinstance(out.reason, p.Reason)


@settings(max_examples=1500, deadline=None)
@given(st.data())
def test_bit_flips_of_valid_datagrams_are_rejected_or_exact(data):
    good = p.encode_sample(sample(wind_speed=12.0, rope_length=20.0, theta=0.05), KEY)
    i = data.draw(st.integers(0, len(good) - 1))
    bit = data.draw(st.integers(0, 7))
    flipped = bytearray(good)
    flipped[i] ^= 1 << bit
    out = p.decode(bytes(flipped), KEY)
    # with the tag checked, no single flipped bit gets through
    assert isinstance(out, p.Rejected)


def test_documented_example_bytes():
    """docs/protocol.md shows these exact bytes; the doc and the code must not drift."""
    data = p.encode_sample(
        p.Sample(crane_id=3, sequence=17, timestamp=1_765_000_000.25, values={"wind_speed": 12.5})
    )
    assert data.hex() == (
        "4352534e01010000030000001100000090200b164245060008000100000000004841ef5912a8"
    )


def test_storm_channels_and_criteria_keep_their_bits():
    ids = {n: p.CHANNEL_BY_NAME[n].id for n in ("trolley_brake", "gantry_brake", "rail_clamps")}
    assert ids == {"trolley_brake": 21, "gantry_brake": 22, "rail_clamps": 23}
    assert p.CHANNEL_BY_NAME["storm_pin"].id == 24
    assert max(c.id for c in p.CHANNELS) < 32  # the 32-bit mask still holds them
    assert p.CRITERIA[8:13] == (
        "runaway",
        "brake_margin",
        "buffer_impact",
        "wind_limit",
        "model_disagrees",
    )
    out = p.decode(p.encode_sample(sample(trolley_brake=1.0, storm_pin=0.0)))
    assert out.values == {"trolley_brake": 1.0, "storm_pin": 0.0}
    assert p.decode(p.encode_sample(sample(rail_clamps=2.0))).reason is p.Reason.OUT_OF_RANGE


def test_unbounded_brake_margin_is_capped_on_the_wire_never_infinite():
    msg = p.VerdictMessage(
        crane_id=1,
        sequence=1,
        timestamp=2.0,
        verdict=p.Verdict.DANGER,
        criteria=("runaway", "brake_margin", "wind_limit"),
        indicators={"brake_margin_trolley": math.inf, "brake_margin_gantry": 0.8, "gust": 27.5},
    )
    out = p.decode(p.encode_verdict(msg))
    assert out.indicators["brake_margin_trolley"] == p.MARGIN_CAP == 99.0
    assert out.indicators["brake_margin_gantry"] == pytest.approx(0.8)
    assert out.indicators["gust"] == 27.5
    assert set(out.criteria) == {"runaway", "brake_margin", "wind_limit"}
    unknown = p.decode(p.encode_verdict(p.VerdictMessage(1, 2, 2.0, p.Verdict.SAFE)))
    assert math.isnan(unknown.indicators["brake_margin_gantry"])  # NaN: not worked out


def test_a_verdict_without_the_storm_values_still_decodes():
    values = [1.0] * p.VERDICT_FIELDS_V1_0
    payload = struct.pack("<BBHI", 1, 0, 3, 1 << 2) + struct.pack(f"<{len(values)}f", *values)
    good = p.encode_verdict(p.VerdictMessage(1, 1, 2.0, p.Verdict.SAFE))
    old = reframe(good[: p.HEADER_SIZE] + payload + good[-4:], length=len(payload))
    out = p.decode(old)
    assert isinstance(out, p.VerdictMessage) and out.criteria == ("lift_off",)
    assert out.indicators["max_speed"] == 1.0 and math.isnan(out.indicators["gust"])
    cut = reframe(good[: p.HEADER_SIZE] + payload[:-4] + good[-4:], length=len(payload) - 4)
    assert p.decode(cut).reason is p.Reason.BAD_LENGTH
