"""``cranesense serve`` and ``cranesense emulate`` as real processes on 127.0.0.1."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time

import pytest

from cranesense.store.database import SQLiteStore
from tests.service_process import CLI, free_port, get, metric, running_service, wait_http  # noqa: F401 (imported from here)


@pytest.fixture
def service(tmp_path):
    with running_service(tmp_path) as running:
        yield running


def emulate(udp: int, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*CLI, "emulate", *args, "--to", f"127.0.0.1:{udp}"],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_emulator_to_service_to_http_and_store_then_clean_stop(service):
    proc, udp, base, db = service
    done = emulate(udp, "calm", "--speed", "20", "--cranes", "2")
    assert done.returncode == 0, done.stderr
    time.sleep(0.6)  # beyond the 0.3 s stale bound
    cranes = json.loads(get(base + "/cranes"))
    assert [c["crane_id"] for c in cranes] == [1, 2]
    assert all(c["verdict"] == "UNKNOWN" and "stale" in c["criteria"] for c in cranes)
    metrics = get(base + "/metrics")
    accepted = float(
        re.search(r"^cranesense_datagrams_accepted_total (\S+)$", metrics, re.M).group(1)
    )
    assert accepted == 2 * 1001
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0
    assert "2002 samples" in out
    with SQLiteStore(db) as store:
        assert store.count("samples") == 2002
        safe = [v["verdict"] for v in store.verdicts(1)]
    assert safe.count("SAFE") == len(safe) - 1 and safe[-1] == "UNKNOWN"


def test_kill_minus_9_under_load_keeps_every_committed_sample(service):
    proc, udp, base, db = service
    load = subprocess.Popen(
        [
            *CLI,
            "emulate",
            "paper-hazard",
            "--to",
            f"127.0.0.1:{udp}",
            "--speed",
            "5",
            "--cranes",
            "4",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        committed = 0.0
        deadline = time.monotonic() + 60
        while committed < 1500 and time.monotonic() < deadline:
            metrics = get(base + "/metrics")
            committed = float(
                re.search(r"^cranesense_samples_committed (\S+)$", metrics, re.M).group(1)
            )
            time.sleep(0.05)
        assert committed >= 1500
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        load.kill()
        load.wait(10)
    with SQLiteStore(db) as store:
        assert store.count("samples") >= committed


def test_steering_with_one_worker_is_noted_not_ignored_silently(capsys):
    from cranesense.cli.main import app

    # the crane is unknown: the command stops after its checks, before it binds anything
    args = ["serve", "--model", "gaps", "--steering", "dispatcher", "--crane", "no-such-crane"]
    with pytest.raises(SystemExit) as exit_:
        app(args, prog_name="cranesense")
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2
    assert err[0] == "note: --steering dispatcher has no effect with one worker"
    assert err[1].startswith("error:") and "no-such-crane" in err[1]


def test_bad_addresses_and_keys_are_one_line_errors(tmp_path, cli_error):
    short_key = tmp_path / "k"
    short_key.write_bytes(b"short")
    for args in (
        ["serve", "--model", "gaps", "--listen", "nowhere"],
        ["serve", "--model", "gaps", "--http", "127.0.0.1:99999"],
        ["serve", "--model", "gaps", "--key-file", str(short_key)],
        ["serve", "--model", "gaps", "--adhesion-factor", "1.5"],
        ["serve", "--model", "gaps", "--workers", "2", "--steering", "sideways"],
        ["emulate", "calm", "--to", "127.0.0.1:1", "--fault", "melt=1"],
        ["emulate", "calm", "--to", "127.0.0.1:1", "--speed", "warp"],
        ["serve", "--model", "gaps", "--fusion"],
        ["serve", "--model", "gaps", "--history", str(tmp_path)],
        ["serve", "--model", str(tmp_path / "none"), "--fusion"],
        ["emulate", "calm", "--to", "127.0.0.1:1", "--plant-fault", "settlement=RL:0.005"],
        ["emulate", "plant", "--to", "127.0.0.1:1", "--plant-fault", "settlement=XX:0.005"],
        ["emulate", "plant", "--to", "127.0.0.1:1", "--model-rate", "30"],
    ):
        line = cli_error(args)
        # it names what was wrong: the option, or the value given (or a part of it)
        given = [p for a in args[1:] if a != "--to" for p in a.split("=")[0].split(":")[:1]]
        assert any(g in line for g in given if g not in ("127.0.0.1",)), (args, line)
