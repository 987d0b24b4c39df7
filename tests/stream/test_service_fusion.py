"""The service with data-model fusion per crane, fed the fusion plant's sensors over UDP."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from cranesense.fusion.bank import FusionBank
from cranesense.fusion.loop import FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.scenario import parse_faults
from cranesense.spec import WHEELS
from cranesense.store.database import SQLiteStore
from cranesense.stream.emulator import Emulator
from cranesense.stream.service import RETRAINER_START
from tests.stream.test_service import get_json, start, stop

# the tiny model's window error is about 0.9 on the healthy crane, 1.9 with 8 mm of settlement
CONFIG = FusionConfig(retrain_mode="inline", epsilon=1.3, window=6, collect=1e9)
DURATION = 10.0
SPEED = 4.0


def plant_run(crane, faults):
    plant = Plant(crane, parse_faults(faults), model_rate=50.0, move_duration=5.0, seed=6)
    return plant.run(DURATION)


def test_fused_cranes_see_the_settlement_drift_and_dead_sensors(tmp_path, crane, tiny_model):
    runs = {
        1: plant_run(crane, []),
        2: plant_run(crane, ["settlement=RL:0.008"]),
        3: plant_run(crane, ["sensor=wind_speed:dead:0:4"]),
    }

    async def main():
        bank = FusionBank(tiny_model, crane, CONFIG)
        service, store, _, transport = await start(tmp_path, crane, bank)
        try:
            await asyncio.gather(
                *(
                    Emulator.from_plant(run, crane_ids=[cid]).play(
                        service.listen_address, speed=SPEED
                    )
                    for cid, run in runs.items()
                )
            )
            cards = {cid: (await get_json(service, f"/cranes/{cid}"))[1] for cid in runs}
        finally:
            await stop(service, store, transport)
        return cards

    cards = asyncio.run(main())
    with SQLiteStore(tmp_path / "svc.db") as store:
        events = {cid: [e["kind"] for e in store.events() if e["source"] == cid] for cid in runs}
        stored = {cid: store.verdicts(cid) for cid in runs}
        counts = {cid: store.count("samples", cid) for cid in runs}

    # every reading of every sensor was stored, and each crane's loop ran on them
    for cid, run in runs.items():
        assert counts[cid] == Emulator.from_plant(run).n_samples
        assert cards[cid]["fusion"]["model_version"] == 1

    # the healthy and the settled crane: same moves, same noise; the model cannot tell them
    # apart, the fused loads (corrected through the gap sensors) can
    sur = {
        c: np.array([cards[c]["fusion"]["surrogate_wheel_load"][w] for w in WHEELS]) for c in (1, 2)
    }
    np.testing.assert_allclose(sur[1], sur[2], rtol=0, atol=0.03 * np.abs(sur[1]).max())
    late = {c: [v for v in stored[c] if v["verdict"] != "UNKNOWN"][-100:] for c in (1, 2)}
    fused_rl = {c: np.mean([v["wheel_load_RL"] for v in late[c]]) for c in (1, 2)}
    true_rl = {c: runs[c].truth[-250:, 2].mean() for c in (1, 2)}
    assert true_rl[2] < 0.9 * true_rl[1]
    assert abs((fused_rl[1] - fused_rl[2]) / (true_rl[1] - true_rl[2]) - 1.0) < 0.35
    assert cards[1]["fusion"]["flags"] == []
    assert cards[1]["fusion"]["drift_detected"] is False and "drift" not in events[1]
    assert cards[2]["fusion"]["drift_detected"] is True and "drift" in events[2]
    assert any("model drift" in r for r in cards[2]["reasons"])

    # a dead anemometer: the model's input is gone, the crane is UNKNOWN, never judged on it
    assert cards[3]["verdict"] == "UNKNOWN"
    assert cards[3]["criteria"] == ["invalid_data"]
    assert cards[3]["reasons"] == ["sensor wind_speed: dead (a model input)"]
    assert any(v["verdict"] != "UNKNOWN" for v in stored[3])  # judged while it worked


def test_the_plant_stream_keeps_each_sensor_at_its_rate(crane):
    from cranesense.fusion.plant import sensor
    from cranesense.stream import protocol as proto

    run = plant_run(crane, [])
    em = Emulator.from_plant(run, crane_ids=[4])
    decoded = [proto.decode(d) for _, _, d in em.datagrams(1.8e9)]
    assert all(isinstance(m, proto.Sample) and m.crane_id == 4 for m in decoded)
    times = np.array([m.timestamp for m in decoded])
    assert np.all(np.diff(times) > 0)
    for ch in ("wind_speed", "theta", "rail_gap_RL", "trolley_torque"):
        n = sum(ch in m.values for m in decoded)
        # the plant drops a reading that would land in the next move's first step
        assert abs(n - sensor(ch).rate * DURATION) <= 2 + DURATION / 5.0, ch
    moves = np.array([m.values["move_number"] for m in decoded])
    assert moves[0] == 0 and set(np.unique(moves)) == {0.0, 1.0}
    assert np.all(np.diff(moves) >= 0)


def test_fused_cranes_with_a_corner_load_model_are_judged_on_the_six(
    tmp_path, crane, tiny_corner_model
):
    run = plant_run(crane, [])

    async def main():
        bank = FusionBank(tiny_corner_model, crane, CONFIG)
        service, store, _, transport = await start(tmp_path, crane, bank)
        try:
            await Emulator.from_plant(run, crane_ids=[5]).play(service.listen_address, SPEED)
            card = (await get_json(service, "/cranes/5"))[1]
        finally:
            await stop(service, store, transport)
        return card

    card = asyncio.run(main())
    with SQLiteStore(tmp_path / "svc.db") as store:
        rows = store.verdicts(5)
    judged = [v for v in rows if v["verdict"] != "UNKNOWN"]
    assert len(judged) > 0.8 * len(rows)
    assert not any("model_failed" in v["criteria"] for v in rows)
    assert all(np.isfinite(v["wheel_load_RL"]) for v in judged)
    # the model's corner estimates are not stored as the corner load cells' readings
    assert all(v["gantry_load_A1"] is None for v in rows)
    assert card["fusion"]["model_version"] == 1


def test_the_service_reads_no_datagram_before_its_retraining_worker_has_started(
    tmp_path, crane, tiny_model
):
    # the worker's start-up (spawn, seconds of imports) runs on the CPU the verdicts leave:
    # beside a stream it held verdicts up; the service now listens once it is done
    from cranesense.fusion.retrain import RetrainQueue

    class SlowStart(RetrainQueue):
        def wait_ready(self, timeout=None):
            self.waited = timeout
            time.sleep(0.5)  # as a spawned worker importing
            self.ready_at = time.monotonic()
            return super().wait_ready(timeout)

    async def main():
        queue = SlowStart("thread")
        bank = FusionBank(tiny_model, crane, CONFIG, retrainer=queue)
        t0 = time.monotonic()
        service, store, _, transport = await start(tmp_path, crane, bank)
        listening = time.monotonic()
        try:
            return queue, t0, listening, service._sock is not None
        finally:
            await stop(service, store, transport)

    queue, t0, listening, bound = asyncio.run(main())
    assert bound and queue.waited == RETRAINER_START
    assert t0 + 0.5 <= queue.ready_at <= listening
