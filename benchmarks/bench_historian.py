"""The fleet historian under load: two stations' services into one PostgreSQL, next to SQLite.

1. SQLite: two ``cranesense serve`` processes (two stations), each with its own file, K cranes
   each at 100 Hz for S seconds: datagrams lost, verdict p99, rows/s stored.
2. PostgreSQL: the same two services into one database (a throwaway server on 127.0.0.1 with
   fsync on): the same figures and the database's CPU share (its processes' CPU time over the
   wall time, in cores).
3. Outage: the same load for S + 2 x OUTAGE seconds; PostgreSQL is stopped for OUTAGE seconds and
   started again: rows lost (samples and verdicts the services took against those in the
   database after the spool drained) and the time from the restart to an empty spool.

Run: ``python benchmarks/bench_historian.py [--model gaps|MODEL_DIR] [--cranes 25]
[--seconds 30] [--outage 30]``.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_service import CLI, cpu_seconds, free_port, health
from common import cpu_name
from cranesense.scenario import scenario_toml
from cranesense.spec import load_scenario
from cranesense.store.postgres import PostgresStore
from tests.pgserver import PostgresServer


class Station:
    """One ``cranesense serve`` process writing to ``db``."""

    def __init__(self, model: str, db: str, station: str, folder: Path, env: dict) -> None:
        self.udp, web = free_port(), free_port(socket.SOCK_STREAM)
        self.base = f"http://127.0.0.1:{web}"
        self.station = station
        args = [*CLI, "serve", "--model", model, "--db", db, "--station", station]
        args += ["--spool", str(folder / f"spool-{station}.db")]
        args += ["--listen", f"127.0.0.1:{self.udp}", "--http", f"127.0.0.1:{web}"]
        args += ["--stale-periods", "50", "--no-advice"]
        self.proc = subprocess.Popen(
            args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env
        )
        deadline = time.monotonic() + 180
        while True:
            try:
                health(self.base)
                return
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit(f"service did not start: {self.proc.stderr.read()}") from None
                time.sleep(0.3)

    def metric(self, name: str) -> float:
        with urllib.request.urlopen(self.base + "/metrics", timeout=5) as r:
            for line in r.read().decode().splitlines():
                if line.startswith(name + " ") or line.startswith(name + "{"):
                    return float(line.rsplit(" ", 1)[1])
        return float("nan")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(120)


def postgres_cpu(server: PostgresServer) -> float:
    """CPU seconds of the server's processes (the postmaster and its children)."""
    root = int((server.data / "postmaster.pid").read_text().split()[0])
    total = 0.0
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(entry) == root or int(stat[1]) == root:
            total += (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
    return total


def play(stations: list[Station], cranes: int, seconds: float, folder: Path) -> list[int]:
    """Every station's K cranes at 100 Hz for ``seconds`` at once; datagrams sent to each."""
    scenario = folder / f"hazard-{seconds:g}s.toml"
    scenario.write_text(scenario_toml(load_scenario("paper-hazard").replace(duration=seconds)))
    # new crane ids each phase: a crane's sequence numbers starting again would be rejected as
    # replays until they pass the last one seen
    first = [health(s.base)["sessions"] * 1000 + 1 for s in stations]
    procs = [
        subprocess.Popen(
            [
                *CLI,
                "emulate",
                str(scenario),
                "--to",
                f"127.0.0.1:{s.udp}",
                "--cranes",
                str(cranes),
                "--crane-id",
                str(f),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for s, f in zip(stations, first, strict=True)
    ]
    sent = []
    for p in procs:
        out, err = p.communicate()
        if p.returncode != 0:
            raise SystemExit(err)
        sent.append(int(out.split("sent ")[1].split()[0]))
    return sent


def load(stations, cranes, seconds, folder, server=None) -> dict:
    before = [health(s.base) for s in stations]
    cpu0 = [cpu_seconds(s.proc.pid) for s in stations]
    db0 = postgres_cpu(server) if server else 0.0
    t0 = time.monotonic()
    sent = play(stations, cranes, seconds, folder)
    time.sleep(1.0)
    wall = time.monotonic() - t0
    after = [health(s.base) for s in stations]
    return {
        "sent": sum(sent),
        "lost": sum(
            n - (a["accepted"] - b["accepted"]) for n, a, b in zip(sent, after, before, strict=True)
        ),
        "p99_ms": max(1e3 * a["latency"]["p99"] for a in after),
        "stored_rows_per_s": sum(
            a["samples_committed"] - b["samples_committed"]
            for a, b in zip(after, before, strict=True)
        )
        / wall,
        "service_cpu": [
            round((cpu_seconds(s.proc.pid) - c) / wall, 2)
            for s, c in zip(stations, cpu0, strict=True)
        ],
        "db_cpu": (postgres_cpu(server) - db0) / wall if server else None,
    }


def outage(stations, cranes, seconds, down, folder, server, url) -> dict:
    result: dict = {}
    total = seconds + 2 * down

    def cut() -> None:
        time.sleep(seconds / 2)
        server.stop()
        result["spooled_peak"] = 0.0
        end = time.monotonic() + down
        while time.monotonic() < end:
            result["spooled_peak"] = max(
                result["spooled_peak"],
                sum(s.metric("cranesense_store_spooled_rows") for s in stations),
            )
            time.sleep(1.0)
        server.start()
        restarted = time.monotonic()
        while sum(s.metric("cranesense_store_spooled_rows") for s in stations) > 0:
            if time.monotonic() - restarted > 600:
                break
            time.sleep(0.5)
        result["drain_s"] = time.monotonic() - restarted

    before = [health(s.base)["accepted"] for s in stations]
    cutter = threading.Thread(target=cut)
    cutter.start()
    sent = play(stations, cranes, total, folder)
    cutter.join()
    time.sleep(2.0)
    accepted = sum(health(s.base)["accepted"] for s in stations) - sum(before)
    for s in stations:
        s.stop()  # flushes: every accepted sample is then in the database or the spool
    with PostgresStore(url, readonly=True) as db:
        stored = sum(db.count("samples", station=s.station) for s in stations)
    result.update(sent=sum(sent), lost_datagrams=sum(sent) - accepted, stored_samples=stored)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default="gaps")
    parser.add_argument("--cranes", type=int, default=25)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--outage", type=float, default=30.0)
    args = parser.parse_args()
    print(f"{cpu_name()}, {os.cpu_count()} CPUs, load average {os.getloadavg()}")
    folder = Path(tempfile.mkdtemp(prefix="bench-historian-"))
    env = os.environ.copy()
    server = PostgresServer(durable=True)
    server.start()
    try:
        env["PGPASSFILE"] = str(server.passfile(folder))
        os.environ["PGPASSFILE"] = env["PGPASSFILE"]
        url = server.create_database("fleet")
        for backend in ("sqlite", "postgres"):
            stations = [
                Station(
                    args.model,
                    url if backend == "postgres" else str(folder / f"{name}.db"),
                    name,
                    folder,
                    env,
                )
                for name in ("station-a", "station-b")
            ]
            try:
                r = load(
                    stations,
                    args.cranes,
                    args.seconds,
                    folder,
                    server if backend == "postgres" else None,
                )
            finally:
                if backend == "sqlite":
                    for s in stations:
                        s.stop()
            print(f"{backend}: 2 stations x {args.cranes} cranes x 100 Hz, {args.seconds:g} s: {r}")
        # the PostgreSQL services go on under the outage
        before = {}
        with PostgresStore(url, readonly=True) as db:
            for s in stations:
                before[s.station] = db.count("samples", station=s.station)
        acc0 = sum(health(s.base)["accepted"] for s in stations)
        o = outage(stations, args.cranes, args.seconds, args.outage, folder, server, url)
        stored_new = o["stored_samples"] - sum(before.values())
        accepted_new = o["sent"] - o["lost_datagrams"]
        print(
            f"outage: PostgreSQL stopped {args.outage:g} s under load: sent {o['sent']}, "
            f"datagrams lost {o['lost_datagrams']}, samples accepted {accepted_new}, "
            f"stored {stored_new}, rows lost {accepted_new - stored_new}, "
            f"spool peak {o['spooled_peak']:.0f} rows, drained {o['drain_s']:.1f} s after the "
            f"restart (accepted counter before: {acc0})"
        )
        print(f"load average at the end {os.getloadavg()}")
    finally:
        server.destroy()


if __name__ == "__main__":
    main()
