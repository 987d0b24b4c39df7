"""The portal's additions to datagram version 1: corner loads and girder wind in, corner
criteria and values out; older senders' samples and verdicts still valid."""

from __future__ import annotations

import math
import struct

import pytest

from cranesense.stream import protocol as p
from tests.stream.test_protocol import KEY, reframe, sample

CORNER_LOADS = {"gantry_load_A1": 512e3, "gantry_load_A2": 498e3, "gantry_load_B1": 0.0}


def test_portal_channels_keep_their_bits_and_fit_the_mask():
    ids = {c.name: c.id for c in p.CHANNELS[25:]}
    assert ids == {
        "gantry_load_A1": 25,
        "gantry_load_A2": 26,
        "gantry_load_B1": 27,
        "gantry_load_B2": 28,
        "girder_wind_speed": 29,
    }
    assert max(c.id for c in p.CHANNELS) < 32
    assert p.CRITERIA[13:] == (
        "corner_load_warning",
        "corner_load_alarm",
        "corner_lift_off",
        "stability_margin",
    )
    assert p.VERDICT_FIELDS[:13] == p.VERDICT_FIELDS[: p.VERDICT_FIELDS_V1_1]  # appended only


def test_sample_round_trip_with_and_without_the_corner_channels():
    old = {"wind_speed": 12.5, "trolley_x": 1.25, "storm_pin": 1.0}
    out = p.decode(p.encode_sample(sample(**old), KEY), KEY)
    assert isinstance(out, p.Sample) and out.values == old
    new = {**old, **CORNER_LOADS, "gantry_load_B2": -2.5e3, "girder_wind_speed": 27.0}
    out = p.decode(p.encode_sample(sample(**new), KEY), KEY)
    assert isinstance(out, p.Sample) and out.values.keys() == new.keys()
    for name, v in new.items():
        assert out.values[name] == pytest.approx(v, rel=1e-7)  # float32 holds N to 0.03 N
    # an older sender's datagram is byte for byte what it was: the same mask and payload
    assert p.sample_payload(old) == struct.pack(
        "<I3f",
        1 << 0 | 1 << 18 | 1 << 24,
        *(old[k] for k in ("wind_speed", "trolley_x", "storm_pin")),
    )


def test_corner_values_out_of_range_or_nan_reject_the_sample():
    far = p.decode(p.encode_sample(sample(gantry_load_A1=2e8)))
    assert far.reason is p.Reason.OUT_OF_RANGE and "gantry_load_A1" in far.detail
    bad = p.decode(p.encode_sample(sample(girder_wind_speed=math.nan)))
    assert bad.reason is p.Reason.NON_FINITE


def test_verdict_round_trip_with_the_corner_criteria_and_values():
    msg = p.VerdictMessage(
        crane_id=4,
        sequence=8,
        timestamp=3.0,
        verdict=p.Verdict.DANGER,
        criteria=("corner_lift_off", "stability_margin", "brake_margin"),
        indicators={**CORNER_LOADS, "stability_margin": 0.97, "gust": 30.0},
    )
    out = p.decode(p.encode_verdict(msg, KEY), KEY)
    assert isinstance(out, p.VerdictMessage)
    assert set(out.criteria) == {"corner_lift_off", "stability_margin", "brake_margin"}
    assert out.indicators["gantry_load_B1"] == 0.0
    assert out.indicators["gantry_load_A1"] == 512e3
    assert out.indicators["stability_margin"] == pytest.approx(0.97)
    assert math.isnan(out.indicators["gantry_load_B2"])  # not sent: NaN
    # a crane without a portal: the same payload size, the portal's values NaN
    plain = p.decode(p.encode_verdict(p.VerdictMessage(1, 1, 1.0, p.Verdict.SAFE)))
    assert math.isnan(plain.indicators["stability_margin"])


def test_a_verdict_from_a_service_before_the_portal_still_decodes():
    values = [2.0] * p.VERDICT_FIELDS_V1_1
    payload = struct.pack("<BBHI", 1, 0, 3, 1 << 9) + struct.pack(f"<{len(values)}f", *values)
    good = p.encode_verdict(p.VerdictMessage(1, 1, 2.0, p.Verdict.SAFE))
    old = reframe(good[: p.HEADER_SIZE] + payload + good[-4:], length=len(payload))
    out = p.decode(old)
    assert isinstance(out, p.VerdictMessage) and out.criteria == ("brake_margin",)
    assert out.indicators["gust"] == 2.0
    assert math.isnan(out.indicators["stability_margin"])
    # a criteria bit beyond the table is still refused
    forged = struct.pack("<BBHI", 1, 0, 3, 1 << len(p.CRITERIA)) + payload[8:]
    bad = reframe(good[: p.HEADER_SIZE] + forged + good[-4:], length=len(forged))
    assert p.decode(bad).reason is p.Reason.OUT_OF_RANGE
