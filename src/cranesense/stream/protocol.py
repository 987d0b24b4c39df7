"""The cranesense UDP datagram format, version 1 (specified in docs/protocol.md).

Little-endian. Every datagram is ``header | payload | CRC32 [| HMAC-SHA256 tag]`` and at most
:data:`MAX_DATAGRAM` bytes. :func:`decode` never raises on bad bytes: it returns a
:class:`Rejected` with a reason from :class:`Reason`. Channel values are SI (m, s, N, N*m, rad,
m/s, kg).
"""

from __future__ import annotations

import enum
import functools
import hashlib
import hmac
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

MAGIC = b"CRSN"
VERSION = 1
MAX_DATAGRAM = 1472
"""Largest datagram: an Ethernet MTU of 1500 less the IPv4 and UDP headers."""
TAG_SIZE = 32

_HEADER = struct.Struct("<4sBBHIIqH")
"""magic, version, message type, flags, crane id, sequence, timestamp [us], payload length."""
HEADER_SIZE = _HEADER.size
_CRC = struct.Struct("<I")
_MASK = struct.Struct("<I")
FLAG_HMAC = 0x0001


class MessageType(enum.IntEnum):
    SAMPLE = 1
    VERDICT = 2


@dataclass(frozen=True)
class Channel:
    """One measured channel: its id (bit in the channel mask), unit and valid range."""

    id: int
    name: str
    unit: str
    low: float
    high: float


CHANNELS: tuple[Channel, ...] = (
    Channel(0, "wind_speed", "m/s", -80.0, 120.0),
    Channel(1, "wind_direction", "rad", -7.0, 7.0),
    Channel(2, "payload_mass", "kg", 0.0, 5.0e5),
    Channel(3, "trolley_torque", "N*m", -1.0e6, 1.0e6),
    Channel(4, "gantry_torque", "N*m", -1.0e6, 1.0e6),
    Channel(5, "hoist_torque", "N*m", -1.0e6, 1.0e6),
    Channel(6, "hoist_speed", "m/s", -10.0, 10.0),
    Channel(7, "trolley_speed", "m/s", -20.0, 20.0),
    Channel(8, "gantry_speed", "m/s", -20.0, 20.0),
    Channel(9, "theta", "rad", -1.6, 1.6),
    Channel(10, "phi", "rad", -1.6, 1.6),
    Channel(11, "rope_length", "m", 0.0, 500.0),
    Channel(12, "rope_tension", "N", -1.0e4, 1.0e7),
    Channel(13, "lateral_offset", "m", -0.5, 0.5),
    Channel(14, "rail_gap_FL", "m", -0.1, 0.5),
    Channel(15, "rail_gap_FR", "m", -0.1, 0.5),
    Channel(16, "rail_gap_RL", "m", -0.1, 0.5),
    Channel(17, "rail_gap_RR", "m", -0.1, 0.5),
    Channel(18, "trolley_x", "m", -1.0e4, 1.0e4),
    Channel(19, "gantry_y", "m", -1.0e5, 1.0e5),
    Channel(20, "move_number", "1", 0.0, 1.6e7),
    # brake, clamp and pin states: 1 applied (engaged), 0 released
    Channel(21, "trolley_brake", "1", 0.0, 1.0),
    Channel(22, "gantry_brake", "1", 0.0, 1.0),
    Channel(23, "rail_clamps", "1", 0.0, 1.0),
    Channel(24, "storm_pin", "1", 0.0, 1.0),
    # the portal, where a crane has them: bogie load cells (or leg load pins) per corner and
    # an anemometer on the girder top; a lifted corner's cell may read a little below zero
    Channel(25, "gantry_load_A1", "N", -1.0e6, 1.0e8),
    Channel(26, "gantry_load_A2", "N", -1.0e6, 1.0e8),
    Channel(27, "gantry_load_B1", "N", -1.0e6, 1.0e8),
    Channel(28, "gantry_load_B2", "N", -1.0e6, 1.0e8),
    Channel(29, "girder_wind_speed", "m/s", -80.0, 120.0),
)
CHANNEL_BY_NAME = {c.name: c for c in CHANNELS}


class Verdict(enum.IntEnum):
    """Verdict codes on the wire (same names as :class:`cranesense.safety.Verdict`)."""

    SAFE = 0
    WARNING = 1
    DANGER = 2
    UNKNOWN = 3


CRITERIA: tuple[str, ...] = (
    "wheel_load_warning",
    "wheel_load_alarm",
    "lift_off",
    "lateral_offset",
    "vertical_lift",
    "invalid_data",
    "stale",
    "model_failed",
    "runaway",
    "brake_margin",
    "buffer_impact",
    "wind_limit",
    "model_disagrees",
    "corner_load_warning",
    "corner_load_alarm",
    "corner_lift_off",
    "stability_margin",
)
"""Criteria that can fire, in bit order of the verdict's criteria mask."""

VERDICT_FIELDS: tuple[str, ...] = (
    "wheel_load_FL",
    "wheel_load_FR",
    "wheel_load_RL",
    "wheel_load_RR",
    "lateral_offset",
    "vertical_lift",
    "data_age",
    "max_trolley_torque",
    "max_gantry_torque",
    "max_speed",
    "brake_margin_trolley",
    "brake_margin_gantry",
    "gust",
    "gantry_load_A1",
    "gantry_load_A2",
    "gantry_load_B1",
    "gantry_load_B2",
    "stability_margin",
)
"""Values of a verdict, in payload order. The brake margins are capped at
:data:`MARGIN_CAP` (unbounded without wind); NaN where unknown (the portal's values for a
crane that sends no corner loads nor girder wind)."""
VERDICT_FIELDS_V1_0 = 10
"""Fields of the first version-1 verdicts (before the storm values): still decoded."""
VERDICT_FIELDS_V1_1 = 13
"""Fields of the version-1 verdicts with the storm values, before the portal's: still decoded."""
MARGIN_CAP = 99.0
"""Largest brake margin a verdict datagram carries: an unbounded margin (no wind) reads so."""
_CAPPED = frozenset({"brake_margin_trolley", "brake_margin_gantry"})
_VERDICT_HEAD = struct.Struct("<BBHI")
"""verdict, advice flags, model version, criteria mask."""
ADVICE_FLAGS: tuple[str, ...] = ("stop_recommended", "wind_pre_alarm", "wind_alarm")
"""Bits of the verdict's advice flags byte."""


class Reason(enum.StrEnum):
    """Why a datagram was rejected (counted by the service under these names)."""

    TOO_SHORT = "too_short"
    TOO_LONG = "too_long"
    BAD_MAGIC = "bad_magic"
    BAD_VERSION = "bad_version"
    BAD_TYPE = "bad_type"
    BAD_LENGTH = "bad_length"
    BAD_CRC = "bad_crc"
    MISSING_HMAC = "missing_hmac"
    BAD_HMAC = "bad_hmac"
    UNKNOWN_CHANNEL = "unknown_channel"
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"


class Sample(NamedTuple):
    """A sensor sample: channel name -> value (only the channels sent)."""

    # a named tuple, not a frozen dataclass: one is built per datagram, and a frozen
    # dataclass's __init__ costs three times a tuple's

    crane_id: int
    sequence: int
    timestamp: float  # s since the Unix epoch, sender's clock
    values: dict[str, float]


@dataclass(frozen=True)
class VerdictMessage:
    """A verdict for one crane with its indicators and the criteria that fired."""

    crane_id: int
    sequence: int
    timestamp: float
    verdict: Verdict
    criteria: tuple[str, ...] = ()
    model_version: int = 0
    indicators: dict[str, float] = field(default_factory=dict)
    flags: tuple[str, ...] = ()


@dataclass(frozen=True)
class Rejected:
    reason: Reason
    detail: str = ""


Message = Sample | VerdictMessage


def _frame(
    msg_type: int, crane_id: int, sequence: int, timestamp: float, payload: bytes, key: bytes | None
) -> bytes:
    flags = FLAG_HMAC if key else 0
    head = _HEADER.pack(
        MAGIC,
        VERSION,
        msg_type,
        flags,
        crane_id & 0xFFFFFFFF,
        sequence & 0xFFFFFFFF,
        round(timestamp * 1e6),
        len(payload),
    )
    body = head + payload
    body += _CRC.pack(zlib.crc32(body))
    if key:
        body += hmac.new(key, body, hashlib.sha256).digest()
    if len(body) > MAX_DATAGRAM:
        raise ValueError(f"datagram of {len(body)} bytes exceeds {MAX_DATAGRAM}")
    return body


def encode_sample(sample: Sample, key: bytes | None = None) -> bytes:
    """Frame a sensor sample; channels not in :data:`CHANNELS` raise ``KeyError``."""
    return frame_sample(
        sample.crane_id, sample.sequence, sample.timestamp, sample_payload(sample.values), key
    )


def sample_payload(values: dict[str, float]) -> bytes:
    """The payload of a sample with these channel values (mask, then the values by id)."""
    mask = 0
    ordered = sorted((CHANNEL_BY_NAME[name].id, value) for name, value in values.items())
    for cid, _ in ordered:
        mask |= 1 << cid
    return struct.pack(f"<I{len(ordered)}f", mask, *(v for _, v in ordered))


def frame_sample(
    crane_id: int, sequence: int, timestamp: float, payload: bytes, key: bytes | None = None
) -> bytes:
    """Frame a payload from :func:`sample_payload`: many cranes sending the same values
    share one payload."""
    return _frame(MessageType.SAMPLE, crane_id, sequence, timestamp, payload, key)


def encode_verdict(msg: VerdictMessage, key: bytes | None = None) -> bytes:
    """Frame a verdict message."""
    mask = 0
    for name in msg.criteria:
        mask |= 1 << CRITERIA.index(name)
    values = [float(msg.indicators.get(name, math.nan)) for name in VERDICT_FIELDS]
    for k, name in enumerate(VERDICT_FIELDS):
        if name in _CAPPED and values[k] > MARGIN_CAP:
            values[k] = MARGIN_CAP  # never infinity on the wire
    flags = sum(1 << ADVICE_FLAGS.index(name) for name in set(msg.flags))
    payload = _VERDICT_HEAD.pack(int(msg.verdict), flags, msg.model_version & 0xFFFF, mask)
    payload += struct.pack(f"<{len(values)}f", *values)
    return _frame(MessageType.VERDICT, msg.crane_id, msg.sequence, msg.timestamp, payload, key)


def decode(data: bytes, key: bytes | None = None) -> Message | Rejected:
    """Parse and check one datagram; with ``key`` an HMAC tag is required and verified."""
    if len(data) > MAX_DATAGRAM:
        return Rejected(Reason.TOO_LONG, f"{len(data)} bytes")
    if len(data) < HEADER_SIZE + _CRC.size:
        return Rejected(Reason.TOO_SHORT, f"{len(data)} bytes")
    magic, version, msg_type, flags, crane_id, seq, stamp, length = _HEADER.unpack_from(data)
    if magic != MAGIC:
        return Rejected(Reason.BAD_MAGIC)
    if version != VERSION:
        return Rejected(Reason.BAD_VERSION, f"version {version}")
    tagged = bool(flags & FLAG_HMAC)
    end = HEADER_SIZE + length
    expected = end + _CRC.size + (TAG_SIZE if tagged else 0)
    if len(data) != expected:
        return Rejected(Reason.BAD_LENGTH, f"{len(data)} bytes, header says {expected}")
    (crc,) = _CRC.unpack_from(data, end)
    if crc != zlib.crc32(data[:end]):
        return Rejected(Reason.BAD_CRC)
    if key:
        if not tagged:
            return Rejected(Reason.MISSING_HMAC)
        tag = hmac.new(key, data[: end + _CRC.size], hashlib.sha256).digest()
        if not hmac.compare_digest(tag, data[end + _CRC.size :]):
            return Rejected(Reason.BAD_HMAC)
    payload = data[HEADER_SIZE:end]
    timestamp = stamp / 1e6
    if msg_type == MessageType.SAMPLE:
        return _decode_sample(payload, crane_id, seq, timestamp)
    if msg_type == MessageType.VERDICT:
        return _decode_verdict(payload, crane_id, seq, timestamp)
    return Rejected(Reason.BAD_TYPE, f"type {msg_type}")


@dataclass(frozen=True)
class _Layout:
    """How a payload with one channel mask unpacks: its struct, names and ranges."""

    values: struct.Struct
    channels: tuple[Channel, ...]
    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]


@functools.lru_cache(maxsize=1024)
def _layout(mask: int) -> _Layout | None:
    """The layout of a channel mask, or None if it names a channel outside the table."""
    ids = [i for i in range(32) if mask >> i & 1]
    if any(i >= len(CHANNELS) for i in ids):
        return None
    chans = tuple(CHANNELS[i] for i in ids)
    return _Layout(
        struct.Struct(f"<{len(ids)}f"),
        chans,
        tuple(c.name for c in chans),
        tuple((c.low, c.high) for c in chans),
    )


def _decode_sample(payload: bytes, crane_id: int, seq: int, timestamp: float) -> Sample | Rejected:
    if len(payload) < 4:
        return Rejected(Reason.BAD_LENGTH, "no channel mask")
    (mask,) = _MASK.unpack_from(payload)
    layout = _layout(mask)
    if layout is None:
        return Rejected(Reason.UNKNOWN_CHANNEL, f"mask {mask:#x}")
    if len(payload) != 4 + layout.values.size:
        n = len(layout.names)
        return Rejected(Reason.BAD_LENGTH, f"{n} channels in {len(payload)} bytes")
    raw = layout.values.unpack_from(payload, 4)
    # the ranges are finite, so one comparison also refuses NaN and Inf
    for value, (low, high) in zip(raw, layout.bounds, strict=True):
        if not low <= value <= high:
            return _refuse_value(layout, raw)
    return Sample(crane_id, seq, timestamp, dict(zip(layout.names, raw, strict=True)))


def _refuse_value(layout: _Layout, raw: tuple[float, ...]) -> Rejected:
    """Why the first bad value of a sample is bad."""
    for ch, value in zip(layout.channels, raw, strict=True):
        if not math.isfinite(value):
            return Rejected(Reason.NON_FINITE, ch.name)
        if not ch.low <= value <= ch.high:
            return Rejected(Reason.OUT_OF_RANGE, f"{ch.name} = {value:g} {ch.unit}")
    return Rejected(Reason.OUT_OF_RANGE)  # pragma: no cover (a value failed above)


def _decode_verdict(
    payload: bytes, crane_id: int, seq: int, timestamp: float
) -> VerdictMessage | Rejected:
    n = (len(payload) - _VERDICT_HEAD.size) // 4
    if n not in (len(VERDICT_FIELDS), VERDICT_FIELDS_V1_1, VERDICT_FIELDS_V1_0) or len(payload) != (
        _VERDICT_HEAD.size + 4 * n
    ):
        return Rejected(Reason.BAD_LENGTH, f"verdict payload of {len(payload)} bytes")
    code, flag_bits, version, mask = _VERDICT_HEAD.unpack_from(payload)
    if code not in Verdict._value2member_map_:
        return Rejected(Reason.OUT_OF_RANGE, f"verdict code {code}")
    if mask >> len(CRITERIA):
        return Rejected(Reason.OUT_OF_RANGE, f"criteria mask {mask:#x}")
    if flag_bits >> len(ADVICE_FLAGS):
        return Rejected(Reason.OUT_OF_RANGE, f"advice flags {flag_bits:#x}")
    values = struct.unpack_from(f"<{n}f", payload, _VERDICT_HEAD.size)
    criteria = tuple(name for i, name in enumerate(CRITERIA) if mask >> i & 1)
    indicators = dict.fromkeys(VERDICT_FIELDS, math.nan)
    indicators.update(zip(VERDICT_FIELDS, values, strict=False))
    flags = tuple(name for i, name in enumerate(ADVICE_FLAGS) if flag_bits >> i & 1)
    return VerdictMessage(
        crane_id, seq, timestamp, Verdict(code), criteria, version, indicators, flags
    )


# -- batch decoding -------------------------------------------------------------------------
BATCH_MIN = 24
"""Fewest datagrams of one length that :func:`decode_batch` reads as one array."""
_RECORD_HEAD = [
    ("magic", "S4"),
    ("version", "u1"),
    ("type", "u1"),
    ("flags", "<u2"),
    ("crane_id", "<u4"),
    ("sequence", "<u4"),
    ("stamp", "<i8"),
    ("length", "<u2"),
    ("mask", "<u4"),
]


@functools.lru_cache(maxsize=64)
def _sample_record(n_values: int, tagged: bool) -> np.dtype:
    """A sample datagram with ``n_values`` channels as one packed numpy record."""
    fields = [*_RECORD_HEAD, ("values", "<f4", (n_values,)), ("crc", "<u4")]
    if tagged:
        fields.append(("tag", "V32"))
    return np.dtype(fields)


@functools.lru_cache(maxsize=1024)
def _bounds(mask: int) -> tuple[np.ndarray, np.ndarray] | None:
    layout = _layout(mask)
    if layout is None:
        return None
    lo, hi = zip(*layout.bounds, strict=True) if layout.bounds else ((), ())
    return np.array(lo, dtype=np.float32), np.array(hi, dtype=np.float32)


def decode_batch(datagrams: Sequence[bytes], key: bytes | None = None) -> list[Message | Rejected]:
    """:func:`decode` of many datagrams: the same answers, in order, in fewer steps.

    Sample datagrams of one length are read as one numpy structured array (header, mask,
    values, CRC), checked together (magic, version, type, length, ranges); the CRC and the HMAC
    tag are checked per datagram. Anything the batch path does not pass (a verdict, a malformed
    or out-of-range datagram) goes through :func:`decode`, which says why.
    """
    out: list[Message | Rejected | None] = [None] * len(datagrams)
    tagged = bool(key)
    fixed = HEADER_SIZE + _MASK.size + _CRC.size + (TAG_SIZE if tagged else 0)
    by_length: dict[int, list[int]] = {}
    for i, d in enumerate(datagrams):
        by_length.setdefault(len(d), []).append(i)
    for length, idx in by_length.items():
        n_values, rest = divmod(length - fixed, 4)
        # a few datagrams decode faster one by one than through numpy's set-up
        if rest or n_values < 0 or length > MAX_DATAGRAM or len(idx) < BATCH_MIN:
            continue
        rec = np.frombuffer(
            b"".join([datagrams[i] for i in idx]), dtype=_sample_record(n_values, tagged)
        )
        ok = (
            (rec["magic"] == MAGIC)
            & (rec["version"] == VERSION)
            & (rec["type"] == int(MessageType.SAMPLE))
            & (rec["length"] == _MASK.size + 4 * n_values)
            & (((rec["flags"] & FLAG_HMAC) != 0) == tagged)
        )
        masks = rec["mask"]
        values = rec["values"]
        names: dict[int, tuple[str, ...]] = {}
        for mask in np.unique(masks[ok]).tolist():
            sel = ok & (masks == mask)
            bounds = _bounds(mask)
            if bounds is None or len(bounds[0]) != n_values:
                ok &= ~sel
                continue
            lo, hi = bounds
            # NaN compares false: a non-finite value fails the range check too
            inside = ((values >= lo) & (values <= hi)).all(axis=1)
            ok &= ~sel | inside
            names[mask] = _layout(mask).names  # type: ignore[union-attr]
        rows = np.flatnonzero(ok)
        if rows.size == 0:
            continue
        end = HEADER_SIZE + _MASK.size + 4 * n_values
        crcs = rec["crc"][rows].tolist()
        cranes = rec["crane_id"][rows].tolist()
        seqs = rec["sequence"][rows].tolist()
        stamps = (rec["stamp"][rows] / 1e6).tolist()  # us to s, exactly as one by one
        row_masks = masks[rows].tolist()
        row_values = values[rows].tolist()
        for r, crc, cid, seq, stamp, mask, vals in zip(
            rows.tolist(), crcs, cranes, seqs, stamps, row_masks, row_values, strict=True
        ):
            data = datagrams[idx[r]]
            if crc != zlib.crc32(data[:end]):
                continue
            if tagged:
                tag = hmac.new(key, data[: end + _CRC.size], hashlib.sha256).digest()  # type: ignore[arg-type]
                if not hmac.compare_digest(tag, data[end + _CRC.size :]):
                    continue
            out[idx[r]] = Sample(cid, seq, stamp, dict(zip(names[mask], vals, strict=True)))
    return [decode(d, key) if m is None else m for d, m in zip(datagrams, out, strict=True)]
