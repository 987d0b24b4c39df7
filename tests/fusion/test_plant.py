"""The emulated plant: its faults, its sensors' rates and faults."""

from __future__ import annotations

import numpy as np
import pytest

from cranesense.fusion.plant import SENSORS, Plant
from cranesense.scenario import FaultError, PlantFaults, SensorFault, parse_faults
from cranesense.spec import load_crane

CRANE = load_crane()


def test_settlement_moves_the_true_loads_by_k_delta_over_4_and_not_the_physics_model():
    run = Plant(CRANE, parse_faults(["settlement=RL:0.002"], onset=0.0), move_duration=4.0).run(4)
    change = CRANE.wheels.stiffness * 0.002 / 4
    at_rest = run.truth[0] - run.physics[0]
    np.testing.assert_allclose(at_rest, [change, -change, -change, change], rtol=0.02)
    assert np.allclose(run.physics[0], run.nominal, rtol=1e-3)


def test_onset_and_a_heavier_gate():
    run = Plant(CRANE, parse_faults(["gate-mass=1.2"], onset=4.0), move_duration=4.0).run(8)
    assert not run.faulty[0] and run.faulty[-1]
    first, second = run.truth[run.move == 0][0], run.truth[run.move == 1][0]
    assert first.sum() == pytest.approx(run.physics[0].sum(), rel=1e-3)
    assert second.sum() - run.physics[run.move == 1][0].sum() == pytest.approx(
        0.2 * 20000 * 9.80665, rel=0.01
    )


def test_each_sensor_reports_at_its_rate():
    run = Plant(CRANE, move_duration=4.0).run(4)
    counts: dict[str, int] = {}
    for s in run.samples():
        for ch, vals in s.readings.items():
            counts[ch] = counts.get(ch, 0) + len(vals)
    for spec in SENSORS:
        assert counts[spec.channel] == pytest.approx(4 * spec.rate, abs=1)


def test_stuck_and_dead_sensors():
    faults = PlantFaults(
        sensors=(
            SensorFault("rope_tension", "stuck", start=1.0),
            SensorFault("theta", "dead", start=1.0),
        )
    )
    run = Plant(CRANE, faults, move_duration=4.0).run(4)
    late = [s for s in run.samples() if s.time > 1.1]
    assert len({v for s in late for v in s.readings.get("rope_tension", ())}) == 1
    assert not any("theta" in s.readings for s in late)


def test_a_fault_on_a_channel_the_plant_does_not_measure_is_refused():
    with pytest.raises(FaultError, match="rail_gap_RL"):
        Plant(CRANE, parse_faults(["sensor=rail_gap_XX:stuck"]))
