"""The vectorised bank against the one-crane reference loop, on plant streams with faults."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from cranesense.fusion.bank import MOVE_CHANNEL, FusionBank
from cranesense.fusion.loop import Fusion, FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.fusion.retrain import RetrainResult
from cranesense.scenario import PlantFaults, SensorFault, parse_faults
from cranesense.spec import load_crane
from tests.tolerances import EPS32, float32_atol, float64_atol

CRANE = load_crane()
# the tiny model's window error is about 0.9 on the healthy crane and 1.9 with 8 mm of
# settlement: epsilon between them separates the two
CONFIG = FusionConfig(retrain_mode="inline", epsilon=1.3, window=6, collect=4.0, retry_after=1e9)


class Better:
    """Stands in for the retraining: the same network, accepted, with a bias to carry over."""

    def __init__(self):
        self.calls = 0

    def __call__(self, job):
        self.calls += 1
        bias = np.array([2e3, -1e3, 3e3, 0.0, 1e-4, 0.0])
        return RetrainResult(copy.deepcopy(job.model), 0.7, 0.02, bias, 5, 0.1, 2, 1)


def stream(faults, duration, seed):
    run = Plant(CRANE, faults, model_rate=50.0, move_duration=4.0, seed=seed).run(duration)
    out = []
    for s, move in zip(run.samples(), run.move, strict=True):
        out.append(replace(s, readings={**s.readings, MOVE_CHANNEL: (float(move),)}))
    return out


def test_bank_matches_the_reference_loop_with_faults_drift_and_swaps(tiny_model):
    sensors = (
        SensorFault("rope_tension", "dropout", 0.3, start=2.0),
        SensorFault("rail_gap_FL", "spike", 0.05, start=1.0),
        SensorFault("theta", "stuck", start=9.0),
        SensorFault("lateral_offset", "dead", start=13.0),
    )
    duration = 30.0
    streams = {
        4: stream(PlantFaults(), duration, seed=1),
        2: stream(parse_faults(["settlement=RL:0.008"]), duration, seed=2),
        9: stream(PlantFaults(sensors=sensors), duration, seed=3),
        6: stream(replace(parse_faults(["settlement=FR:0.008"]), sensors=sensors[:2]), duration, 4),
    }
    bank_trainer, ref_trainer = Better(), Better()
    bank = FusionBank(tiny_model, CRANE, CONFIG, trainer=bank_trainer)
    alone = {k: Fusion(tiny_model, CRANE, CONFIG, trainer=ref_trainer) for k in streams}
    n = min(len(v) for v in streams.values())
    in_network_units = tiny_model.output_scaler_.scale_
    last: dict[int, tuple] = {}
    bank_events = {k: [] for k in streams}
    seen_flags = set()
    versions = set()
    for j in range(n):
        # cranes arrive in a different order each step, and one sits out every fifth step
        keys = sorted(streams) if j % 2 else sorted(streams, reverse=True)
        if j % 5 == 4:
            keys = keys[1:]
        fused = bank.fuse(keys, [streams[k][j] for k in keys])
        for k, got in zip(keys, fused, strict=True):
            s = streams[k][j]
            counter = s.readings[MOVE_CHANNEL]
            new_move = counter != last.get(k)
            last[k] = counter
            readings = {c: v for c, v in s.readings.items() if c != MOVE_CHANNEL}
            ref = alone[k].update(replace(s, readings=readings, new_move=new_move))
            est = got.estimate
            # filters, stiffness and the physics channel are float64 work on the same readings
            np.testing.assert_allclose(est.physics, ref.physics, atol=float64_atol(ref.physics))
            # what passes through the surrogate rounds in float32 (batched vs alone)
            loads = float32_atol(ref.wheel_loads, ulps=1e3)
            np.testing.assert_allclose(est.wheel_loads, ref.wheel_loads, atol=loads)
            np.testing.assert_allclose(got.outputs[:4], ref.wheel_loads, atol=loads)
            lat = float32_atol([ref.lateral_offset, CRANE.wheels.flange_clearance], ulps=1e3)
            assert abs(est.lateral_offset - ref.lateral_offset) <= lat
            unit_error = (est.surrogate - ref.surrogate) * in_network_units
            assert np.max(np.abs(unit_error)) <= 1e3 * EPS32
            assert abs(est.window_error - ref.window_error) <= 1e3 * EPS32 * max(
                1.0, ref.window_error
            )
            assert est.flags == ref.flags
            assert est.degraded == ref.degraded
            assert got.model_version == ref.model_version == alone[k].model_version
            assert got.drift_detected == alone[k].drift_detected
            assert got.retraining == alone[k].retraining
            bank_events[k] += list(got.events)
            seen_flags.update(est.flags)
            versions.add(got.model_version)
    for k, loop in alone.items():
        view = bank.cranes[k]
        # same events at the same sensor times: drift, retraining, acceptance, swap
        assert [(e.time, e.kind) for e in bank_events[k]] == [(e.time, e.kind) for e in loop.events]
        assert [(e.time, e.kind) for e in view.events] == [(e.time, e.kind) for e in loop.events]
        assert abs(view.stiffness - loop.stiffness) <= float64_atol(loop.stiffness)
        np.testing.assert_allclose(
            view.last_inputs, loop.last_inputs, atol=float64_atol(loop.last_inputs)
        )
        assert view.moves_recorded == len(loop._moves)
    # the run exercised what it claims to compare
    kinds = {k: [e.kind for e in loop.events] for k, loop in alone.items()}
    assert kinds[4] == []
    assert kinds[2][:4] == ["drift", "retrain_started", "accepted", "swapped"]
    assert "swapped" in kinds[6]
    assert versions == {1, 2}
    assert bank_trainer.calls == ref_trainer.calls >= 2
    assert {f.split(": ")[1] for f in seen_flags} >= {"dead", "stuck", "spiking"}
