"""Plant fault specifications."""

from __future__ import annotations

import pytest

from cranesense.scenario import FaultError, PlantFaults, parse_fault, parse_faults, ramp_scenario
from cranesense.spec import load_crane


def test_parse_the_command_line_forms():
    assert parse_fault("settlement=RL:0.005").settlement == {"RL": 0.005}
    assert parse_fault("settlement=rl:0.005,FR:-0.001").settlement == {"RL": 0.005, "FR": -0.001}
    assert parse_fault("gate-mass=1.2").payload_factor == 1.2
    assert parse_fault("stiffness=0.8").stiffness_factor == 0.8
    s = parse_fault("sensor=rail_gap_RL:stuck:0:30").sensors[0]
    assert (s.channel, s.kind, s.start) == ("rail_gap_RL", "stuck", 30.0)
    both = parse_faults(["settlement=RL:0.005", "gate-mass=1.2"], onset=60.0)
    assert both.settlement == {"RL": 0.005} and both.payload_factor == 1.2 and both.onset == 60


@pytest.mark.parametrize(
    "text",
    [
        "settlement",
        "settlement=XX:0.005",
        "settlement=RL:abc",
        "settlement=RL:0.5",
        "gate-mass=0",
        "wobble=1",
        "sensor=rail_gap_RL:melted",
    ],
)
def test_bad_faults_say_why(text):
    with pytest.raises(FaultError):
        parse_fault(text)


def test_the_true_crane_and_scenario():
    crane = load_crane()
    f = PlantFaults(settlement={"RL": 0.005}, payload_factor=1.2, stiffness_factor=0.5)
    sc = f.scenario(ramp_scenario(20.0, 10000.0, 20000.0), crane)
    assert sc.track.of("RL") == 0.005 and sc.payload.mass == 24000.0
    assert f.crane(crane).wheels.stiffness == pytest.approx(0.5 * crane.wheels.stiffness)
    assert PlantFaults().crane(crane) is crane
    assert not PlantFaults().mechanical and f.mechanical
    assert "settlement RL 5 mm" in f.label()
