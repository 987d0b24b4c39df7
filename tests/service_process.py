"""``cranesense serve`` as a real process on 127.0.0.1, for the tests that need one."""

from __future__ import annotations

import contextlib
import re
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

CLI = [sys.executable, "-m", "cranesense.cli.main"]
LIGHT_PORTAL = Path(__file__).parents[1] / "docs" / "cranes" / "light-portal.toml"
"""A light crane whose portal tips within the wind range (docs/cranes)."""


def light_storm_across(duration: float, peak: float, output_rate: float) -> str:
    """A scenario TOML: the crane parked on its brakes, empty beam, the wind across the rails
    ramping from calm to ``peak`` [m/s] over ``duration`` [s]."""
    return f"""name = "light-storm-across"
duration = {duration!r}
output_rate = {output_rate!r}
[payload]
mass = 0.0
rope_length = 12.0
[trolley]
brake = true
[gantry]
brake = true
[wind]
mean_speed = [[0.0, 0.0], [{duration!r}, {peak!r}]]
direction = 0.0
"""


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get(url: str, token: str | None = None) -> str:
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"} if token else {})
    with urllib.request.urlopen(req, timeout=5) as r:
        return r.read().decode()


def metric(text: str, name: str) -> float:
    return float(re.search(rf"^{name} (\S+)$", text, re.M).group(1))


def wait_http(
    url: str, proc: subprocess.Popen, timeout: float = 60.0, token: str | None = None
) -> None:
    """Wait until ``url`` answers; fail with the service's stderr if it exits first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"service exited: {proc.stderr.read()}")
        try:
            get(url, token)
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError("service did not come up")


class Running(NamedTuple):
    proc: subprocess.Popen
    udp: int
    base: str
    db: Path


@contextlib.contextmanager
def running_service(
    folder: Path,
    *extra: str,
    model: str = "gaps",
    timeout: float = 60.0,
    token: str | None = None,
    stdout: int = subprocess.PIPE,
) -> Iterator[Running]:
    """``cranesense serve --model MODEL`` on free loopback ports with its database in
    ``folder`` and ``extra`` arguments, up when entered, killed (if still running) on exit."""
    udp, web = free_port(), free_port(socket.SOCK_STREAM)
    db = folder / "svc.db"
    proc = subprocess.Popen(
        [
            *CLI, "serve", "--model", model, "--db", str(db),
            "--listen", f"127.0.0.1:{udp}", "--http", f"127.0.0.1:{web}",
            "--stale-periods", "30", *extra,
        ],
        stdout=stdout,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    base = f"http://127.0.0.1:{web}"
    try:
        wait_http(base + "/health", proc, timeout, token)
        yield Running(proc, udp, base, db)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


@contextlib.contextmanager
def emulating(udp: int, *args: str) -> Iterator[subprocess.Popen]:
    """``cranesense emulate ARGS --to 127.0.0.1:UDP``, killed on exit if still running."""
    proc = subprocess.Popen(
        [*CLI, "emulate", *args, "--to", f"127.0.0.1:{udp}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
