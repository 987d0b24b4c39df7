"""The service end to end through real sockets on 127.0.0.1: emulator -> service -> store/HTTP."""

from __future__ import annotations

import asyncio
import json
import math
import os
from collections.abc import Sequence

import aiohttp
import numpy as np
import pytest

from cranesense.fusion.gap_estimator import RailGapEstimator
from cranesense.fusion.plant import plant_channels
from cranesense.spec import load_scenario
from cranesense.store.database import SQLiteStore
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator, Faults
from cranesense.stream.service import VERDICT_COLUMNS, CraneService, ServiceConfig
from cranesense.stream.sockets import dumps, grow_receive_buffer

LOOPBACK = "127.0.0.1"
FAST = 20.0  # times real time


@pytest.fixture(scope="module")
def runs():
    return {
        "calm": plant_channels(load_scenario("calm").replace(duration=4.0)),
        "storm": plant_channels(load_scenario("storm-gust").replace(duration=6.0)),
    }


class Collector(asyncio.DatagramProtocol):
    """Verdict datagrams, in arrival order; a large receive buffer, as a control system's,
    absorbs the burst of verdicts a late batch sends."""

    def __init__(self) -> None:
        self.messages: list[proto.Message] = []

    def connection_made(self, transport) -> None:
        grow_receive_buffer(transport.get_extra_info("socket"), 8 << 20)

    def datagram_received(self, data: bytes, addr) -> None:
        msg = proto.decode(data)
        if not isinstance(msg, proto.Rejected):
            self.messages.append(msg)


async def start(tmp_path, crane, estimator=None, key=None, stale_periods=30.0, **config):
    # 0.3 s: a loaded test machine must not make a live stream look stale
    loop = asyncio.get_running_loop()
    transport, collector = await loop.create_datagram_endpoint(Collector, local_addr=(LOOPBACK, 0))
    store = SQLiteStore(
        tmp_path / "svc.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS)
    )
    service = CraneService(
        estimator or RailGapEstimator(crane),
        crane,
        store,
        ServiceConfig(
            listen=(LOOPBACK, 0),
            http=(LOOPBACK, 0),
            key=key,
            verdict_to=transport.get_extra_info("sockname")[:2],
            stale_periods=stale_periods,
            **config,
        ),
    )
    await service.start()
    return service, store, collector, transport


async def stop(service, store, transport):
    await service.stop()
    store.close()
    transport.close()


async def get_json(service, path):
    host, port = service.http_address
    async with aiohttp.ClientSession() as http, http.get(f"http://{host}:{port}{path}") as r:
        return r.status, (
            await r.json() if r.content_type == "application/json" else await r.text()
        )


def test_storm_danger_calm_safe_then_unknown_when_stale(tmp_path, crane, runs):
    async def main():
        service, store, collector, transport = await start(tmp_path, crane)
        try:
            calm = Emulator(runs["calm"], crane_ids=[1])
            storm = Emulator(runs["storm"], crane_ids=[2])
            await asyncio.gather(
                calm.play(service.listen_address, speed=FAST),
                storm.play(service.listen_address, speed=FAST),
            )
            # UNKNOWN once the stale bound has passed since the last sample was judged; a
            # loaded machine may still be judging the last steps when the emulator returns
            deadline = asyncio.get_running_loop().time() + 5.0
            while True:
                await asyncio.sleep(service.config.stale_after + 0.1)
                _, cranes = await get_json(service, "/cranes")
                done = all(c["verdict"] == "UNKNOWN" for c in cranes)
                if done or asyncio.get_running_loop().time() > deadline:
                    break
            _, two = await get_json(service, "/cranes/2")
            health = await get_json(service, "/health")
            metrics = await get_json(service, "/metrics")
            missing = await get_json(service, "/cranes/99")
        finally:
            await stop(service, store, transport)
        return cranes, two, health, metrics, missing, collector

    cranes, two, health, metrics, missing, collector = asyncio.run(main())
    assert [c["crane_id"] for c in cranes] == [1, 2]
    assert all(c["verdict"] == "UNKNOWN" for c in cranes)  # the streams have ended
    assert "stale" in two["criteria"]
    assert health[1]["sessions"] == 2
    assert 0 < health[1]["latency"]["p50"] <= health[1]["latency"]["p99"] < 1.0
    assert missing[0] == 404
    assert "cranesense_datagrams_accepted_total" in metrics[1]
    with SQLiteStore(tmp_path / "svc.db") as store:
        v1 = [v["verdict"] for v in store.verdicts(1)]
        v2 = store.verdicts(2)
        assert store.count("samples", 1) == Emulator(runs["calm"]).n_samples
    assert set(v1[:-1]) == {"SAFE"} and v1[-1] == "UNKNOWN"
    dangers = [v for v in v2 if v["verdict"] == "DANGER"]
    assert dangers and any("lift_off" in v["criteria"] for v in dangers)
    assert any(v["wheel_load_RR"] == 0.0 for v in dangers)
    # verdict datagrams came back over UDP too, for both cranes
    sent = {m.crane_id for m in collector.messages if isinstance(m, proto.VerdictMessage)}
    assert sent == {1, 2}


def test_hmac_and_faults_are_counted_and_never_stop_the_service(tmp_path, crane, runs):
    key = os.urandom(32)

    async def main():
        service, store, _, transport = await start(tmp_path, crane, key=key)
        try:
            good = Emulator(
                runs["calm"],
                crane_ids=[5],
                key=key,
                faults=Faults(duplicate=0.05, reorder=0.05),
                seed=1,
            )
            forged = Emulator(runs["calm"], crane_ids=[5], key=b"wrong key" * 4)
            unsigned = Emulator(runs["calm"], crane_ids=[5])
            loop = asyncio.get_running_loop()
            raw, _ = await loop.create_datagram_endpoint(
                asyncio.DatagramProtocol, remote_addr=service.listen_address
            )
            rng = np.random.default_rng(0)
            for _ in range(300):
                raw.sendto(rng.bytes(int(rng.integers(0, 200))))
            raw.close()
            await asyncio.gather(
                good.play(service.listen_address, speed=FAST),
                forged.play(service.listen_address, speed=FAST),
                unsigned.play(service.listen_address, speed=FAST),
            )
            await asyncio.sleep(0.1)
            return dict(service.rejections), service.accepted
        finally:
            await stop(service, store, transport)

    rejections, accepted = asyncio.run(main())
    n = Emulator(runs["calm"]).n_samples
    assert accepted == n  # every valid sample, once
    assert rejections["bad_hmac"] == n
    assert rejections["missing_hmac"] == n
    assert rejections["duplicate"] > 0
    assert sum(rejections.values()) >= 2 * n + 300 - 5  # random bytes: all rejected
    with SQLiteStore(tmp_path / "svc.db") as store:
        assert store.count("samples", 5) == n


class Exploding(RailGapEstimator):
    def step(self, keys: Sequence[int], x: np.ndarray) -> np.ndarray:
        raise RuntimeError("weights corrupt")


def test_failed_model_and_missing_channel_give_unknown(tmp_path, crane, runs):
    async def main():
        service, store, _, transport = await start(tmp_path, crane, estimator=Exploding(crane))
        try:
            await Emulator(runs["calm"], crane_ids=[1]).play(service.listen_address, FAST)
            partial = {k: v for k, v in runs["calm"].items() if k != "rail_gap_FL"}
            await Emulator(partial, crane_ids=[2]).play(service.listen_address, FAST)
            await asyncio.sleep(0.02)
        finally:
            await stop(service, store, transport)

    asyncio.run(main())
    with SQLiteStore(tmp_path / "svc.db") as store:
        one = store.verdicts(1)
        two = store.verdicts(2)
    assert one and all(v["verdict"] == "UNKNOWN" for v in one)
    assert "model_failed" in one[0]["criteria"]
    assert two and all(v["verdict"] == "UNKNOWN" for v in two)
    assert "rail_gap_FL" in two[0]["reasons"]


def test_advice_is_published_with_the_verdicts(tmp_path, crane):
    from cranesense.advisory import Advisor

    hazard = plant_channels(load_scenario("paper-hazard"))

    async def main():
        loop = asyncio.get_running_loop()
        transport, collector = await loop.create_datagram_endpoint(
            Collector, local_addr=(LOOPBACK, 0)
        )
        store = SQLiteStore(
            tmp_path / "a.db", [c.name for c in proto.CHANNELS], list(VERDICT_COLUMNS)
        )
        service = CraneService(
            RailGapEstimator(crane),
            crane,
            store,
            ServiceConfig(
                listen=(LOOPBACK, 0),
                http=(LOOPBACK, 0),
                stale_periods=30.0,
                verdict_to=transport.get_extra_info("sockname")[:2],
            ),
            advisor=Advisor(crane),
        )
        await service.start()
        try:
            await Emulator(hazard, crane_ids=[3]).play(service.listen_address, FAST)
            _, card = await get_json(service, "/cranes/3")
        finally:
            await stop(service, store, transport)
        return card, collector

    card, collector = asyncio.run(main())
    advice = card["advice"]
    assert advice["stop_recommended"] is True  # 27 m/s is beyond the wind alarm
    assert advice["wind_alarm"] == "alarm"
    assert any("wind" in r for r in advice["reasons"])
    verdicts = sorted(
        (m for m in collector.messages if isinstance(m, proto.VerdictMessage)),
        key=lambda m: m.sequence,
    )
    assert "stop_recommended" in verdicts[-1].flags
    assert verdicts[0].flags == ()  # calm air at the start: no alarm yet
    assert np.isfinite(verdicts[-1].indicators["max_trolley_torque"])


@pytest.mark.parametrize(("model_rate", "judged"), [(100.0, 60), (50.0, 30)])
def test_a_backlog_is_judged_step_by_step_on_the_model_clock(
    tmp_path, crane, runs, model_rate, judged
):
    # 60 samples at 100 Hz arrive before the loop gets to judge any: every model step due
    # among them is judged, in order, none merged into another
    async def main():
        estimator = RailGapEstimator(crane, sample_rate=model_rate)
        service, store, _, transport = await start(tmp_path, crane, estimator)
        try:
            for _, _, data in list(Emulator(runs["calm"], crane_ids=[1]).datagrams(1.8e9))[:60]:
                service.datagram_received(data, ("127.0.0.1", 1))
            await asyncio.sleep(0.05)
        finally:
            await stop(service, store, transport)

    asyncio.run(main())
    with SQLiteStore(tmp_path / "svc.db") as store:
        verdicts = store.verdicts(1)
    assert len(verdicts) == judged
    assert all(v["verdict"] == "SAFE" for v in verdicts)
    rl = [v["wheel_load_RL"] for v in verdicts]
    assert len(set(rl)) > judged // 2  # each from its own step's values, not the newest


class CountingEstimator(RailGapEstimator):
    """Records the cranes of each model call and when it came."""

    def __init__(self, crane, sample_rate: float = 100.0) -> None:
        super().__init__(crane, sample_rate)
        self.calls: list[tuple[float, tuple[int, ...]]] = []

    def step(self, keys, x):
        self.calls.append((asyncio.get_running_loop().time(), tuple(keys)))
        return super().step(keys, x)


def test_cranes_due_within_the_batch_interval_share_one_model_call(tmp_path, crane, runs):
    # the first crane is judged at once; two more that come due inside the interval wait for
    # its end and share one call
    interval = 0.2

    async def main():
        estimator = CountingEstimator(crane)
        service, store, _, transport = await start(
            tmp_path, crane, estimator, batch_interval=interval
        )
        loop = asyncio.get_running_loop()
        try:
            first = {cid: next(iter(Emulator(runs["calm"], crane_ids=[cid]).datagrams(1.8e9)))
                     for cid in (1, 2, 3)}  # fmt: skip
            t0 = loop.time()
            service.datagram_received(first[1][2], (LOOPBACK, 1))
            await asyncio.sleep(0.01)
            service.datagram_received(first[2][2], (LOOPBACK, 1))
            service.datagram_received(first[3][2], (LOOPBACK, 1))
            await asyncio.sleep(2 * interval)
        finally:
            await stop(service, store, transport)
        return t0, estimator.calls

    t0, calls = asyncio.run(main())
    assert [keys for _, keys in calls] == [(1,), (2, 3)]
    assert calls[0][0] - t0 < interval / 2  # alone: no wait
    assert calls[1][0] - calls[0][0] >= interval * 0.95  # together, after the interval


def test_aligned_cranes_fall_due_on_alternate_samples_of_a_slower_model(tmp_path, crane, runs):
    # four cranes sampling at 100 Hz on the same tick, a 50 Hz model: the clocks' phases
    # (step_phase) put two cranes on each sample, where all four fell due on every second one
    async def main():
        estimator = CountingEstimator(crane, sample_rate=50.0)
        service, store, _, transport = await start(tmp_path, crane, estimator, batch_interval=0.0)
        try:
            streams = [Emulator(runs["calm"], crane_ids=[c]).datagrams(1.8e9) for c in range(1, 5)]
            for _ in range(6):
                for stream in streams:
                    service.datagram_received(next(stream)[2], (LOOPBACK, 1))
                await asyncio.sleep(0.02)  # this sample's batch runs
        finally:
            await stop(service, store, transport)
        return [keys for _, keys in estimator.calls]

    assert asyncio.run(main()) == [(1, 3), (2, 4)] * 3


def test_a_sender_clock_set_back_starts_the_crane_over(tmp_path, crane, runs):
    # the PLC's clock corrected an hour back mid-stream: the gust mean, the model state and the
    # advice run on sensor time, so they start over (an hour of readings stamped ahead would
    # stay in the 3 s gust mean for an hour and hide a calm or a rising wind), and it is logged
    sent = [proto.decode(d) for _, _, d in Emulator(runs["storm"], crane_ids=[1]).datagrams(1.8e9)]
    before = sent[:200]
    after = [
        proto.Sample(1, m.sequence, m.timestamp - 3600.0, {**m.values, "wind_speed": 5.0})
        for m in sent[200:400]
    ]
    assert min(m.values["wind_speed"] for m in before) > 8.0

    class Forgetting(RailGapEstimator):
        def __init__(self, crane) -> None:
            super().__init__(crane)
            self.forgotten: list[int] = []

        def forget(self, key):
            self.forgotten.append(key)

    async def main():
        estimator = Forgetting(crane)
        service, store, _, transport = await start(tmp_path, crane, estimator)
        try:
            for k, m in enumerate(before + after):
                service.datagram_received(proto.encode_sample(m), (LOOPBACK, 1))
                if k % 10 == 9:
                    await asyncio.sleep(0.002)
            await asyncio.sleep(0.05)
            return service.sessions[1].verdict, estimator.forgotten
        finally:
            await stop(service, store, transport)

    verdict, forgotten = asyncio.run(main())
    assert forgotten == [1]
    assert verdict["sensor_time"] == pytest.approx(after[-1].timestamp, abs=1e-6)
    assert verdict["indicators"]["gust"] == pytest.approx(5.0, abs=1e-6)  # the new clock's only
    with SQLiteStore(tmp_path / "svc.db") as store:
        events = store.events("clock_set_back")
    assert len(events) == 1
    assert events[0]["detail"]["sensor_time"] == pytest.approx(after[0].timestamp, abs=1e-6)
    assert events[0]["detail"]["last_step"] >= before[-2].timestamp


def test_metrics_expose_the_counts_in_prometheus_text():
    from prometheus_client import generate_latest
    from prometheus_client.parser import text_string_to_metric_families

    from cranesense.stream.service import LATENCY_BUCKETS, _Metrics

    m = _Metrics()
    m.counts.accepted += 7
    m.counts.rejected["bad_crc"] += 2
    m.counts.rejected["duplicate"] += 1
    m.counts.verdicts["DANGER"] += 3
    latencies = [0.0001, 0.003, 0.003, 0.015, 0.7]
    for v in latencies:
        m.counts.observe(v)
    families = {
        f.name: f for f in text_string_to_metric_families(generate_latest(m.registry).decode())
    }
    value = {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for f in families.values()
        for s in f.samples
    }
    assert value[("cranesense_datagrams_accepted_total", ())] == 7
    assert value[("cranesense_datagrams_rejected_total", (("reason", "bad_crc"),))] == 2
    assert value[("cranesense_verdicts_total", (("verdict", "DANGER"),))] == 3
    assert value[("cranesense_verdicts_total", (("verdict", "SAFE"),))] == 0
    for bound in LATENCY_BUCKETS:  # cumulative, as Prometheus reads a histogram
        le = (("le", repr(bound)),)
        assert value[("cranesense_verdict_latency_seconds_bucket", le)] == sum(
            v <= bound for v in latencies
        )
    assert value[("cranesense_verdict_latency_seconds_count", ())] == len(latencies)
    assert value[("cranesense_verdict_latency_seconds_sum", ())] == pytest.approx(sum(latencies))


def test_the_http_json_writes_non_finite_numbers_as_null_and_takes_numpy_values():
    obj = {
        "nan": float("nan"),
        "inf": -math.inf,
        "np": np.float64(1.25),
        "f32": np.float32(0.5),
        "int": np.int64(7),
        "array": np.array([1.0, np.nan]),
        "tuple": (1, "Ü"),
        3: [math.inf, {"deep": float("nan")}],
    }
    back = json.loads(dumps(obj))
    assert back == {
        "nan": None,
        "inf": None,
        "np": 1.25,
        "f32": 0.5,
        "int": 7,
        "array": [1.0, None],
        "tuple": [1, "Ü"],
        "3": [None, {"deep": None}],
    }
    assert "NaN" not in dumps(obj) and "Infinity" not in dumps(obj)  # JSON, not Python's
