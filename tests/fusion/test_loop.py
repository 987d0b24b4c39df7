"""The closed loop: sensor health, drift detection and the guarded model swap."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.fusion.loop import Fusion, FusionConfig
from cranesense.fusion.plant import Plant
from cranesense.fusion.retrain import RetrainResult
from cranesense.scenario import PlantFaults, SensorFault, parse_faults
from cranesense.spec import load_crane

CRANE = load_crane()


def run(fusion, faults, duration, seed=0):
    plant = Plant(CRANE, faults, model_rate=50.0, move_duration=5.0, seed=seed)
    out = [fusion.update(s) for s in plant.run(duration).samples()]
    return out


@pytest.mark.parametrize(
    ("kind", "value", "state"),
    [("dead", 0.0, "dead"), ("stuck", 0.0, "stuck"), ("spike", 0.2, "spiking")],
)
def test_faulty_gap_sensor_is_flagged_and_the_estimate_is_degraded(tiny_model, kind, value, state):
    faults = PlantFaults(sensors=(SensorFault("rail_gap_RL", kind, value, start=3.0),))
    fusion = Fusion(tiny_model, CRANE, FusionConfig(retrain_mode="inline"))
    est = run(fusion, faults, 8.0)
    assert not any(e.degraded for e in est if e.time < 2.5)
    late = [e for e in est if e.time > 6.0]
    assert all(e.degraded for e in late)
    assert all(f"rail_gap_RL: {state}" in e.flags for e in late)
    if state != "spiking":
        # the bad sensor's readings are not used: the physics channel holds its last estimate
        held = [e.physics[2] for e in late]
        assert max(held) == min(held)


def test_spikes_do_not_reach_the_estimate(tiny_model):
    faults = PlantFaults(sensors=(SensorFault("rail_gap_RL", "spike", 0.2, start=0.0),))
    fusion = Fusion(tiny_model, CRANE, FusionConfig(retrain_mode="inline"))
    est = run(fusion, faults, 6.0)
    phys = np.array([e.physics[2] for e in est[50:]])
    # a 10 mm spike is 485 kN at the wheel stiffness; the gated filter never moves that far
    assert np.ptp(phys) < 60e3


class Trainer:
    """Stands in for the retraining: returns a canned result or raises."""

    def __init__(self, outcome):
        self.outcome = outcome
        self.calls = 0

    def __call__(self, job):
        self.calls += 1
        if isinstance(self.outcome, Exception):
            raise self.outcome
        old, new = self.outcome
        return RetrainResult(job.model.__class__(), old, new, np.zeros(6), 1, 0.0, 1, 1)


CFG = FusionConfig(retrain_mode="inline", collect=10.0, window=6, retry_after=1e9)
SETTLED = parse_faults(["settlement=RL:0.005"], onset=0.0)


def test_drift_is_detected_on_settlement(tiny_model):
    fusion = Fusion(tiny_model, CRANE, CFG, trainer=Trainer((1.0, 2.0)))
    run(fusion, SETTLED, 8.0)
    assert fusion.drift_detected
    kinds = [e.kind for e in fusion.events]
    assert kinds[0] == "drift"


@pytest.mark.parametrize(
    ("outcome", "kind"),
    [
        ((0.5, 0.9), "rejected"),
        ((0.5, float("nan")), "rejected"),
        (RuntimeError("boom"), "retrain_failed"),
    ],
)
def test_a_worse_failing_or_nan_retraining_leaves_the_running_model(tiny_model, outcome, kind):
    trainer = Trainer(outcome)
    fusion = Fusion(tiny_model, CRANE, CFG, trainer=trainer)
    run(fusion, SETTLED, 30.0)
    assert trainer.calls == 1
    assert [e.kind for e in fusion.events][-1] == kind
    assert fusion.model is tiny_model
    assert fusion.model_version == 1
    assert not fusion.retraining


def test_a_better_model_is_swapped_in_at_the_next_move(tiny_model):
    import copy

    class Better(Trainer):
        def __call__(self, job):
            self.calls += 1
            return RetrainResult(copy.deepcopy(job.model), 0.7, 0.02, np.zeros(6), 5, 0.1, 2, 1)

    fusion = Fusion(tiny_model, CRANE, CFG, trainer=Better(None))
    est = run(fusion, SETTLED, 35.0)
    kinds = [e.kind for e in fusion.events]
    assert kinds[:4] == ["drift", "retrain_started", "accepted", "swapped"]
    swap = next(e.time for e in fusion.events if e.kind == "swapped")
    assert fusion.model_version == 2 and fusion.model is not tiny_model
    assert {e.model_version for e in est if e.time < swap} == {1}
    assert est[-1].model_version == 2
