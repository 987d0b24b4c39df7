"""The fusion loop with a surrogate that also has the portal's corner loads (ten outputs)."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from cranesense.fusion import retrain
from cranesense.fusion.bank import MOVE_CHANNEL, FusionBank
from cranesense.fusion.loop import Fusion, FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.fusion.retrain import RetrainJob, RetrainResult, fine_tune, physics_targets
from cranesense.scenario import parse_faults
from cranesense.spec import load_crane
from cranesense.surrogate import CORNER_OUTPUTS, OUTPUTS
from tests.tolerances import EPS32, float32_atol, float64_atol

CRANE = load_crane()
# as tests/fusion/test_bank_reference.py: epsilon between the tiny models' window errors on the
# healthy crane and with 8 mm of settlement
CONFIG = FusionConfig(retrain_mode="inline", epsilon=1.3, window=6, collect=4.0, retry_after=1e9)
SETTLED = parse_faults(["settlement=RL:0.008"])
K = len(OUTPUTS)


def samples(faults, duration, seed):
    return Plant(CRANE, faults, model_rate=50.0, move_duration=4.0, seed=seed).run(duration)


@pytest.fixture(scope="module")
def recorded(tiny_corner_model):
    """The moves one loop records on the settled crane (the retraining's input)."""
    fusion = Fusion(tiny_corner_model, CRANE, replace(CONFIG, collect=1e9))
    est = [fusion.update(s) for s in samples(SETTLED, 12.5, seed=2).samples()]
    fusion.close()
    moves = [m for _, m in fusion._moves]
    return fusion, est, moves


def test_the_loop_passes_the_corner_loads_through(tiny_corner_model, recorded):
    _, est, moves = recorded
    running = np.array([np.isfinite(e.corner_loads).all() for e in est])
    assert running.mean() > 0.9
    # NaN only while the model waits for its inputs at a move's start, never a placeholder
    assert all(np.isnan(e.corner_loads).all() for e, r in zip(est, running, strict=True) if not r)
    assert all(e.surrogate.shape == (len(tiny_corner_model.outputs_),) for e in est)
    assert len(moves) == 3
    for m in moves:
        assert m.predicted.shape == m.measured.shape == (m.features.shape[0], K + 4)
        assert np.isnan(m.measured[:, K:]).all()  # nothing on the trolley measures them


def test_fine_tune_moves_the_wheel_loads_and_not_the_corner_loads(tiny_corner_model, recorded):
    fusion, _, moves = recorded
    nominal = fusion._nominal(fusion._last_mass())
    job = RetrainJob(model=tiny_corner_model, moves=moves, nominal=nominal, iterations=0)
    res = fine_tune(job)
    assert res.model.outputs_ == (*OUTPUTS, *CORNER_OUTPUTS)
    assert res.better and res.bias.shape == (K + 4,) and np.isfinite(res.bias).all()
    # the closed-form step shifts the head's bias by the mean scaled residual of the training
    # moves: every prediction moves by that offset, zero for the corner loads (their targets
    # are the model's own predictions)
    train = moves[: len(moves) - res.n_val]
    offset = np.concatenate([physics_targets(m) - m.predicted for m in train])
    offset = np.nanmean(offset, axis=0)
    assert np.all(offset[K:] == 0.0)
    assert np.min(np.abs(offset[:4]) / nominal) > 0.01  # the settlement: the test bites
    old = np.concatenate(tiny_corner_model.predict([m.features for m in moves]))
    new = np.concatenate(res.model.predict([m.features for m in moves]))
    scale = tiny_corner_model.output_scaler_.scale_
    shift = np.broadcast_to(offset * scale, old.shape)  # in the network's float32 units
    np.testing.assert_allclose((new - old) * scale, shift, rtol=0, atol=float32_atol(shift))
    np.testing.assert_allclose(new[:, K:], old[:, K:], rtol=0, atol=float32_atol(old[:, K:]))


def test_fine_tune_with_adam_keeps_the_corner_loads_anchored(
    tiny_corner_model, recorded, monkeypatch
):
    fusion, _, moves = recorded
    nominal = fusion._nominal(fusion._last_mass())
    # on these few moves the offset step alone validates better: rank Adam's candidate first
    # (old, Adam, offset) so that it is the one returned
    ranks = iter([1.0, 0.1, 0.5])
    monkeypatch.setattr(retrain, "_wheel_error", lambda *_: next(ranks))
    job = RetrainJob(model=tiny_corner_model, moves=moves, nominal=nominal, iterations=6)
    res = fine_tune(job)
    assert res.iterations == 6 and np.isfinite(res.bias).all()
    old = np.concatenate(tiny_corner_model.predict([m.features for m in moves]))
    new = np.concatenate(res.model.predict([m.features for m in moves]))
    moved = np.mean(np.abs(new - old) * tiny_corner_model.output_scaler_.scale_, axis=0)
    # the Adam steps ran on the targets with their NaN left out (a NaN would spread to every
    # weight); the shared layers move, so the corner loads do a little (about 1.5 % of the wheel
    # loads' shift here), while the wheel loads follow the settlement
    assert np.max(moved[K:]) < 0.05 * np.mean(moved[:4]), moved


class Better:
    """Stands in for the retraining: the same network, accepted, with a bias to carry over."""

    def __init__(self):
        self.jobs = []

    def __call__(self, job):
        self.jobs.append(job)
        bias = np.array([2e3, -1e3, 3e3, 0.0, 1e-4, 0.0, 5e3, 5e3, 5e3, 5e3])
        return RetrainResult(copy.deepcopy(job.model), 0.7, 0.02, bias, 5, 0.1, 2, 1)


def test_bank_matches_the_reference_loop_with_corner_outputs(tiny_corner_model):
    run = samples(SETTLED, 17.0, seed=2)
    stream = [
        replace(s, readings={**s.readings, MOVE_CHANNEL: (float(m),)})
        for s, m in zip(run.samples(), run.move, strict=True)
    ]
    bank_trainer, ref_trainer = Better(), Better()
    bank = FusionBank(tiny_corner_model, CRANE, CONFIG, trainer=bank_trainer)
    ref_loop = Fusion(tiny_corner_model, CRANE, CONFIG, trainer=ref_trainer)
    assert bank.outputs == OUTPUTS  # what the service judges: the six
    scale = tiny_corner_model.output_scaler_.scale_
    last = None
    for s, plain in zip(stream, run.samples(), strict=True):
        (got,) = bank.fuse([7], [s])
        new_move = s.readings[MOVE_CHANNEL] != last
        last = s.readings[MOVE_CHANNEL]
        ref = ref_loop.update(replace(plain, new_move=new_move))
        assert got.outputs.shape == (K,)
        loads = float32_atol(ref.wheel_loads, ulps=1e3)
        np.testing.assert_allclose(got.outputs[:4], ref.wheel_loads, atol=loads)
        est = got.estimate
        assert np.array_equal(np.isnan(est.surrogate), np.isnan(ref.surrogate))
        unit_error = np.nan_to_num((est.surrogate - ref.surrogate) * scale)
        assert np.max(np.abs(unit_error)) <= 1e3 * EPS32
        np.testing.assert_allclose(est.physics, ref.physics, atol=float64_atol(ref.physics))
        assert got.model_version == ref.model_version
    kinds = [e.kind for e in ref_loop.events]
    assert kinds[:4] == ["drift", "retrain_started", "accepted", "swapped"]
    assert [e.kind for e in bank.cranes[7].events] == kinds
    # both hand the retraining the same ten-column records
    for a, b in zip(bank_trainer.jobs, ref_trainer.jobs, strict=True):
        assert len(a.moves) == len(b.moves) >= 2
        for ma, mb in zip(a.moves, b.moves, strict=True):
            assert ma.measured.shape == mb.measured.shape == (ma.features.shape[0], K + 4)
            assert np.isnan(ma.measured[:, K:]).all()
            assert np.array_equal(np.isnan(ma.predicted), np.isnan(mb.predicted))
            err = np.nan_to_num((ma.predicted - mb.predicted) * scale)
            assert np.max(np.abs(err)) <= 1e3 * EPS32
    assert len(bank_trainer.jobs) == len(ref_trainer.jobs) >= 1


def test_a_model_without_the_trolley_outputs_first_is_refused(tiny_corner_model):
    odd = copy.copy(tiny_corner_model)
    odd.outputs_ = (*CORNER_OUTPUTS, *OUTPUTS)
    with pytest.raises(ValueError, match="needs"):
        Fusion(odd, CRANE, CONFIG)
    with pytest.raises(ValueError, match="needs"):
        FusionBank(odd, CRANE, CONFIG)
