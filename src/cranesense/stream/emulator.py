"""The sensor emulator: plays a run's channels as a real UDP stream, with faults.

Channels are resampled to the emulator's rate from the run's time base, all of them in every
datagram (a channel with no finite value is left out: the portal's of a crane without one);
:meth:`Emulator.from_plant` plays the fusion plant instead: each sensor at its own rate with its
noise and faults, a datagram per reading instant carrying the channels read then and the PLC's
``move_number``. :func:`state_channels` adds a scenario's brake, clamp and pin states
(``[trolley] brake``, ``[gantry] brake``, ``rail_clamps``, ``storm_pin``). Faults (all seeded):
``drop`` (fraction of datagrams lost), ``duplicate``, ``reorder`` (swap with the next),
``corrupt`` (flip one byte), ``nan`` (one channel NaN), ``stop-after`` (seconds, then silence).
Times in s.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, fields

import numpy as np

from cranesense.fusion.plant import PlantRun
from cranesense.spec import Scenario
from cranesense.stream import protocol as proto


def state_channels(scenario: Scenario, channels: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``channels`` with the scenario's brake, clamp and pin states (1 applied, 0 released).

    A ``storm_pin`` channel the run already has (the physics: 1 while an engaged pin holds,
    0 once it has sheared) is kept.
    """
    n = np.asarray(channels["time"]).size
    states = {
        "trolley_brake": scenario.trolley.brake,
        "gantry_brake": scenario.gantry.brake,
        "rail_clamps": scenario.gantry.rail_clamps,
        "storm_pin": scenario.gantry.storm_pin,
    }
    out = dict(channels)
    for name, on in states.items():
        if name not in out:
            out[name] = np.full(n, 1.0 if on else 0.0)
    return out


@dataclass(frozen=True)
class Faults:
    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    nan: float = 0.0
    stop_after: float | None = None

    @classmethod
    def parse(cls, items: Sequence[str]) -> Faults:
        """From ``name=value`` items, e.g. ``["drop=0.01", "stop-after=5"]``."""
        known = {f.name.replace("_", "-"): f.name for f in fields(cls)}
        values: dict[str, float] = {}
        for item in items:
            name, sep, raw = item.partition("=")
            if not sep or name not in known:
                raise ValueError(
                    f"--fault {item!r}: expected one of {', '.join(sorted(known))} as name=value"
                )
            try:
                value = float(raw)
            except ValueError:
                raise ValueError(f"--fault {item!r}: {raw!r} is not a number") from None
            if name != "stop-after" and not 0.0 <= value <= 1.0:
                raise ValueError(f"--fault {item!r}: a fraction must be within 0..1")
            if name == "stop-after" and value < 0:
                raise ValueError(f"--fault {item!r}: a time must not be negative")
            values[known[name]] = value
        return cls(**values)


class Emulator:
    """Datagrams of one or more cranes replaying the same channels.

    Parameters
    ----------
    channels
        Column name -> samples, with a ``time`` column [s]; names outside the protocol's
        channel table are not sent.
    rate
        Datagrams per second per crane [Hz].
    crane_ids
        One stream per id, sequence numbers from 0.
    key
        HMAC key, or None.
    faults
        What goes wrong on the way.
    seed
        Seed of the fault draws.
    """

    def __init__(
        self,
        channels: Mapping[str, np.ndarray],
        rate: float = 100.0,
        crane_ids: Sequence[int] = (1,),
        key: bytes | None = None,
        faults: Faults | None = None,
        seed: int = 0,
    ) -> None:
        if rate <= 0:
            raise ValueError(f"rate must be positive, got {rate}")
        t = np.asarray(channels["time"], dtype=float)
        n = int(np.floor(float(t[-1] - t[0]) * rate + 1e-9)) + 1
        times = np.arange(n) / rate
        # a channel with no finite value is one the crane lacks (the portal's of a crane
        # without one): never sent, where NaN would reject every datagram
        names = [
            c.name
            for c in proto.CHANNELS
            if c.name in channels and np.isfinite(np.asarray(channels[c.name], dtype=float)).any()
        ]
        values = np.column_stack(
            [np.interp(times + t[0], t, np.asarray(channels[c], dtype=float)) for c in names]
        )
        frames = [dict(zip(names, map(float, row), strict=True)) for row in values]
        self._start(times, frames, rate, crane_ids, key, faults, seed)
        self.duration = float(t[-1] - t[0])

    def _start(self, times, frames, rate, crane_ids, key, faults, seed) -> None:
        self.times = np.asarray(times, dtype=float)
        self._frames: list[dict[str, float]] = frames
        self.duration = float(self.times[-1]) if self.times.size else 0.0
        self.rate = rate
        self.crane_ids = tuple(crane_ids)
        self.key = key
        self.faults = faults if faults is not None else Faults()
        self.seed = seed

    @classmethod
    def from_plant(
        cls,
        run: PlantRun,
        crane_ids: Sequence[int] = (1,),
        key: bytes | None = None,
        faults: Faults | None = None,
        seed: int = 0,
    ) -> Emulator:
        """The fusion plant's sensor stream: each reading when its sensor takes it.

        Readings that fall into one model step of the run are spread evenly over that step,
        each instant a datagram with the channels read then, ``payload_mass`` (the declared
        hoisted mass) and ``move_number``.
        """
        dt = 1.0 / run.rate
        times: list[float] = []
        frames: list[dict[str, float]] = []
        for sample, move in zip(run.samples(), run.move, strict=True):
            m = max((len(v) for v in sample.readings.values()), default=0)
            for i in range(m):
                # a channel with fewer readings than the fastest gives its newest ones last
                frame = {
                    ch: float(v[i - (m - len(v))])
                    for ch, v in sample.readings.items()
                    if i >= m - len(v)
                }
                frame["payload_mass"] = sample.payload_mass
                frame["move_number"] = float(move)
                times.append(sample.time - (m - 1 - i) * dt / m - float(run.time[0]))
                frames.append(frame)
        self = cls.__new__(cls)
        duration = times[-1] if times else 0.0
        rate = len(frames) / max(duration, dt)  # datagrams per second per crane
        self._start(times, frames, rate, crane_ids, key, faults, seed)
        return self

    @property
    def n_samples(self) -> int:
        """Samples per crane (before faults)."""
        return len(self._frames)

    def datagrams(self, start: float) -> Iterator[tuple[float, int, bytes]]:
        """``(send time offset [s], crane id, datagram)`` in send order; ``start`` is the
        Unix time of the first sample."""
        rng = np.random.default_rng(self.seed)
        f = self.faults
        held: tuple[float, int, bytes] | None = None
        for k, t in enumerate(self.times):
            if f.stop_after is not None and t > f.stop_after:
                break
            payload = proto.sample_payload(self._frames[k])  # the same for every crane
            for cid in self.crane_ids:
                body = payload
                if f.nan and rng.random() < f.nan:
                    values = dict(self._frames[k])
                    names = list(values)
                    values[names[int(rng.integers(len(names)))]] = float("nan")
                    body = proto.sample_payload(values)
                data = proto.frame_sample(cid, k, start + float(t), body, self.key)
                if f.corrupt and rng.random() < f.corrupt:
                    i = int(rng.integers(len(data)))
                    data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :]
                if f.drop and rng.random() < f.drop:
                    continue
                item = (float(t), cid, data)
                if held is not None:
                    yield item
                    yield held
                    held = None
                    continue
                if f.reorder and rng.random() < f.reorder:
                    held = item
                    continue
                yield item
                if f.duplicate and rng.random() < f.duplicate:
                    yield item
        if held is not None:
            yield held

    async def play(self, target: tuple[str, int], speed: float | None = 1.0) -> int:
        """Send everything to ``target``; returns the number of datagrams sent.

        ``speed`` scales time (1 = real time, 20 = twenty times faster); None sends as fast
        as the loop allows.
        """
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, remote_addr=target
        )
        sent = 0
        start_wall = time.time()
        start = time.monotonic()
        try:
            last = None
            for offset, _, data in self.datagrams(start_wall):
                if offset != last:
                    # one wait per sample instant, all cranes' datagrams then; even behind
                    # schedule (or unpaced) a receiver on this loop gets its turn between
                    # instants: a catch-up burst would overflow its socket buffer
                    last = offset
                    delay = 0.0 if speed is None else start + offset / speed - time.monotonic()
                    await asyncio.sleep(max(delay, 0.0))
                transport.sendto(data)
                sent += 1
        finally:
            transport.close()
        return sent
