"""Datagram decoding rate: the scalar decoder against the batch decoder.

Usage: ``python benchmarks/bench_decode.py [--batch 128] [--key]``. Decodes sample datagrams of
every channel (as the emulator sends them), ``--batch`` at a time as the service's reader drains
them, and prints datagrams per second for :func:`~cranesense.stream.protocol.decode` one by one
and for :func:`~cranesense.stream.protocol.decode_batch`.
"""

from __future__ import annotations

import argparse
import os
import time

from common import cpu_name
from cranesense.stream import protocol as proto


def rate(fn, batches, repeat: int) -> float:
    n = sum(len(b) for b in batches) * repeat
    t0 = time.perf_counter()
    for _ in range(repeat):
        for b in batches:
            fn(b)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--key", action="store_true", help="HMAC-signed datagrams")
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    key = b"k" * 32 if args.key else None
    values = {c.name: 0.5 * (c.low + c.high) for c in proto.CHANNELS}
    data = [
        proto.encode_sample(proto.Sample(1 + i % 150, i, 1.7e9 + i / 100, values), key)
        for i in range(args.batch * 40)
    ]
    batches = [data[i : i + args.batch] for i in range(0, len(data), args.batch)]
    scalar = rate(lambda b: [proto.decode(d, key) for d in b], batches, args.repeat)
    batch = rate(lambda b: proto.decode_batch(b, key), batches, args.repeat)
    print(f"{cpu_name()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print(
        f"{len(proto.CHANNELS)} channels, batches of {args.batch}{', HMAC' if key else ''}: "
        f"scalar {scalar:,.0f} datagrams/s, batch {batch:,.0f} datagrams/s "
        f"({batch / scalar:.2f}x)"
    )


if __name__ == "__main__":
    main()
