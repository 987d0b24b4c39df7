"""Many cranes' fusion loops with batched surrogate steps: the same answers as one loop each."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cranesense.fusion.bank import MOVE_CHANNEL, FusionBank
from cranesense.fusion.loop import Fusion, FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.scenario import PlantFaults, parse_faults
from cranesense.spec import load_crane
from tests.tolerances import EPS32, float32_atol

CRANE = load_crane()
CONFIG = FusionConfig(retrain_mode="inline")


def plant_samples(faults, duration, seed, with_moves=True):
    run = Plant(CRANE, faults, model_rate=50.0, move_duration=4.0, seed=seed).run(duration)
    out = []
    for s, move in zip(run.samples(), run.move, strict=True):
        readings = dict(s.readings)
        if with_moves:
            readings[MOVE_CHANNEL] = (float(move),)
        # the bank learns moves from the counter, not from the flag
        out.append(replace(s, readings=readings, new_move=False))
    return out, run


def test_batched_cranes_match_one_loop_each(tiny_model):
    streams = {
        1: plant_samples(PlantFaults(), 9.0, seed=1)[0],
        7: plant_samples(parse_faults(["settlement=RL:0.005"]), 9.0, seed=2)[0],
        3: plant_samples(parse_faults(["gate-mass=1.2"]), 9.0, seed=3)[0],
    }
    bank = FusionBank(tiny_model, CRANE, CONFIG)
    alone = {k: Fusion(tiny_model, CRANE, CONFIG) for k in streams}
    n = min(len(v) for v in streams.values())
    in_network_units = tiny_model.output_scaler_.scale_
    last = {}
    for j in range(n):
        # cranes arrive in a different order each step, and one sits out every third step
        keys = sorted(streams) if j % 2 else sorted(streams, reverse=True)
        if j % 3 == 2:
            keys = keys[:-1]
        fused = bank.fuse(keys, [streams[k][j] for k in keys])
        for k in keys:
            s = streams[k][j]
            counter = s.readings[MOVE_CHANNEL]
            new_move = counter != last.get(k)
            last[k] = counter
            readings = {c: v for c, v in s.readings.items() if c != MOVE_CHANNEL}
            ref = alone[k].update(replace(s, readings=readings, new_move=new_move))
            got = fused[keys.index(k)]
            # the batched model step rounds in float32 as it likes; the filters carry it on
            loads = float32_atol(ref.wheel_loads, ulps=1e3)
            np.testing.assert_allclose(got.estimate.wheel_loads, ref.wheel_loads, atol=loads)
            np.testing.assert_allclose(got.outputs[:4], ref.wheel_loads, atol=loads)
            # the raw outputs, compared in the network's units (each channel's range is 1)
            unit_error = (got.estimate.surrogate - ref.surrogate) * in_network_units
            assert np.max(np.abs(unit_error)) <= 1e3 * EPS32
            assert got.model_version == ref.model_version == 1
    assert set(bank.cranes) == set(streams)


def test_skipped_steps_are_not_the_same_as_no_skips(tiny_model):
    # the check above could pass if the bank ignored which crane a row belongs to; it must not
    stream = plant_samples(PlantFaults(), 4.0, seed=1)[0]
    other = plant_samples(parse_faults(["settlement=RL:0.008"]), 4.0, seed=5)[0]
    bank = FusionBank(tiny_model, CRANE, CONFIG)
    for a, b in zip(stream, other, strict=False):
        fa, fb = bank.fuse([1, 2], [a, b])
    assert not np.allclose(fa.estimate.physics, fb.estimate.physics)


def test_the_move_counter_restarts_the_loop(tiny_model):
    samples, run = plant_samples(PlantFaults(), 9.0, seed=4)
    bank = FusionBank(tiny_model, CRANE, CONFIG)
    for s in samples:
        bank.fuse([5], [s])
    loop = bank.cranes[5]
    # three moves of 4 s: the loop recorded the two finished ones
    assert loop.moves_recorded == int(run.move.max())


def test_without_a_move_counter_the_stream_is_one_move(tiny_model):
    samples, _ = plant_samples(PlantFaults(), 9.0, seed=4, with_moves=False)
    bank = FusionBank(tiny_model, CRANE, CONFIG)
    for s in samples:
        bank.fuse([5], [s])
    assert bank.cranes[5].moves_recorded == 0
    bank.forget(5)  # stale: the next sample starts a new move
    bank.fuse([5], [replace(samples[-1], time=samples[-1].time + 0.02)])
    assert bank.cranes[5].moves_recorded == 1


def test_drift_events_reach_the_caller(tiny_model):
    # the tiny model's window error is about 0.9 on the healthy crane and 1.9 with 8 mm of
    # settlement: epsilon between them separates the two
    config = FusionConfig(retrain_mode="inline", epsilon=1.3, window=6, collect=1e9)
    seen = {}
    for fault in ([], ["settlement=RL:0.008"]):
        samples, _ = plant_samples(parse_faults(fault), 14.0, seed=6)
        bank = FusionBank(tiny_model, CRANE, config)
        kinds = []
        for s in samples:
            (f,) = bank.fuse([9], [s])
            kinds += [e.kind for e in f.events]
        seen[bool(fault)] = (kinds, f.drift_detected)
    assert seen[False] == ([], False)
    assert seen[True][0] == ["drift"]
    assert seen[True][1]
