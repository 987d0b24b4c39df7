"""The service sees the storm: runaway, brake margins, wind limit and measured lift-off, through
real sockets (emulator -> service -> HTTP, verdict datagrams, Prometheus and the store)."""

from __future__ import annotations

import asyncio
import math
import re
from collections.abc import Sequence

import numpy as np
import pytest

from cranesense.fusion import NominalLoads
from cranesense.fusion.estimator import OUTPUTS
from cranesense.fusion.plant import plant_channels
from cranesense.spec import WHEELS, load_scenario
from cranesense.store.database import SQLiteStore
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator, state_channels
from cranesense.stream.service import ServiceConfig
from tests.stream.test_service import FAST, get_json, start, stop


class NominalSurrogate:
    """A stand-in surrogate that never sees a wheel lift: nominal loads for the hoisted mass,
    no offset, no lift (the estimate the measured evidence must overrule)."""

    def __init__(self, crane) -> None:
        self._nominal = NominalLoads(crane)

    features = ("wind_speed", "payload_mass")
    outputs = OUTPUTS
    sample_rate = 50.0
    version = 7

    def step(self, keys: Sequence[int], x: np.ndarray) -> np.ndarray:
        rows = []
        for mass in x[:, 1].tolist():
            n = self._nominal(mass)
            rows.append([*(n[w] for w in WHEELS), 0.0, 0.0])
        return np.array(rows)

    def forget(self, key: int) -> None:
        pass


def played(name: str) -> dict[str, np.ndarray]:
    sc = load_scenario(name)
    return state_channels(sc, plant_channels(sc))


@pytest.fixture(scope="module")
def storms():
    return {1: played("storm-gust"), 2: played("paper-hazard"), 3: played("calm")}


def still_air(seconds: float = 0.5) -> dict[str, np.ndarray]:
    """A parked crane, brakes on, no wind: margins unbounded."""
    t = np.array([0.0, seconds])
    const = {
        "wind_speed": 0.0,
        "wind_direction": 0.0,
        "payload_mass": 1500.0,
        "trolley_torque": 0.0,
        "gantry_torque": 0.0,
        "hoist_speed": 0.0,
        "trolley_speed": 0.0,
        "gantry_speed": 0.0,
        "trolley_x": 0.0,
        "gantry_y": 0.0,
        "trolley_brake": 1.0,
        "gantry_brake": 1.0,
        "rail_clamps": 0.0,
        "storm_pin": 0.0,
        **{f"rail_gap_{w}": 0.0 for w in WHEELS},
    }
    return {"time": t, **{k: np.full(2, v) for k, v in const.items()}}


def test_a_surrogate_only_service_sees_the_storm(tmp_path, crane, storms):
    async def main():
        service, store, collector, transport = await start(tmp_path, crane, NominalSurrogate(crane))
        try:
            streams = {**storms, 4: still_air(12.0)}
            await asyncio.gather(
                *(
                    Emulator(ch, crane_ids=[cid]).play(service.listen_address, speed=FAST)
                    for cid, ch in streams.items()
                )
            )
            await asyncio.sleep(0.05)
            still = (await get_json(service, "/cranes/4"))[1]
            hazard = (await get_json(service, "/cranes/2"))[1]
            metrics = (await get_json(service, "/metrics"))[1]
        finally:
            await stop(service, store, transport)
        return still, hazard, metrics, collector

    still, hazard, metrics, collector = asyncio.run(main())
    with SQLiteStore(tmp_path / "svc.db") as store:
        stored = {cid: store.verdicts(cid) for cid in (1, 2, 3, 4)}

    # storm-gust: RR measured off its rail; the nominal surrogate alone would say SAFE
    gust_danger = [v for v in stored[1] if v["verdict"] == "DANGER" and "lift_off" in v["criteria"]]
    assert gust_danger and any(
        "RR wheel measured off its rail" in v["reasons"] for v in gust_danger
    )
    # paper-hazard: the trolley runs away while the crane works above the wind limit
    danger = [v for v in stored[2] if v["verdict"] == "DANGER"]
    assert any("runaway" in v["criteria"] for v in danger)
    assert any("wind_limit" in v["criteria"] for v in danger)
    assert any("brake_margin" in v["criteria"] for v in danger)
    assert min(v["brake_margin_trolley"] for v in stored[2]) < crane.safety.brake_margin_alarm
    assert max(v["gust"] for v in stored[2]) > max(v["gust_alarm"] for v in stored[2])
    # calm stays SAFE; a crane in still air has an unbounded margin
    assert {v["verdict"] for v in stored[3]} == {"SAFE"}
    assert stored[4] and {v["verdict"] for v in stored[4]} == {"SAFE"}
    assert stored[4][-1]["brake_margin_trolley"] == math.inf

    # HTTP: null where unbounded, the runaway named with its speed
    assert still["storm"]["brake_margin"] == {"trolley": None, "gantry": None}
    assert still["indicators"]["brake_margin_trolley"] is None
    assert hazard["storm"]["gust_limits"]["alarm"] > 0
    # the last verdict of paper-hazard may be after the runaway: look at the stored reasons
    assert any(re.search(r"trolley runaway: \+\d\.\d\d m/s", v["reasons"]) for v in danger)

    # verdict datagrams: capped, never infinite; the storm criteria have their bits
    msgs = [m for m in collector.messages if isinstance(m, proto.VerdictMessage)]
    quiet = [m.indicators["brake_margin_trolley"] for m in msgs if m.crane_id == 4]
    assert quiet and set(quiet) == {proto.MARGIN_CAP}
    hazards = [m for m in msgs if m.crane_id == 2]
    assert any({"runaway", "wind_limit"} <= set(m.criteria) for m in hazards)
    assert all(math.isfinite(m.indicators["gust"]) for m in hazards)

    # Prometheus counts each criterion
    counted = dict(re.findall(r'cranesense_criteria_total\{criterion="(\w+)"\} (\S+)', metrics))
    assert set(counted) == set(proto.CRITERIA)
    assert float(counted["runaway"]) > 0 and float(counted["lift_off"]) > 0
    # the nominal surrogate kept RR loaded while its gap said lifted, step after step
    assert float(counted["model_disagrees"]) > 0
    assert any("model_disagrees" in v["criteria"] for v in stored[1])


def test_the_advisor_saying_stop_is_never_safe(tmp_path, crane):
    """A stop recommendation with nothing else firing still gives WARNING (wind_limit)."""

    class Stop:
        def __init__(self) -> None:
            self.seen = 0

        def update(self, crane_id, measured, now):
            self.seen += 1

        def advice(self, crane_id):
            return _Advice()

        def forget(self, crane_id):
            pass

    async def main():
        service, store, _, transport = await start(tmp_path, crane, NominalSurrogate(crane))
        service.advisor = Stop()
        try:
            await Emulator(still_air(), crane_ids=[5]).play(service.listen_address, speed=FAST)
            await asyncio.sleep(0.05)
            card = (await get_json(service, "/cranes/5"))[1]
        finally:
            await stop(service, store, transport)
        return card

    card = asyncio.run(main())
    assert card["verdict"] == "WARNING" and card["criteria"] == ["wind_limit"]
    assert "the operating advisor recommends stopping" in card["reasons"]


class _Advice:
    def to_json(self) -> dict:
        return {
            "stop_recommended": True,
            "wind_alarm": "alarm",
            "max_trolley_torque": 0.0,
            "max_gantry_torque": 0.0,
            "max_speed": 0.0,
            "reasons": ["wind alarm"],
        }


def test_the_rail_adhesion_factor_is_checked():
    with pytest.raises(ValueError, match="adhesion factor"):
        ServiceConfig(adhesion_factor=0.0)
    assert ServiceConfig(adhesion_factor=0.55).adhesion_factor == 0.55


def test_the_emulator_plays_the_brake_clamp_and_pin_states():
    sc = load_scenario("paper-hazard")
    sc = sc.model_copy(update={"gantry": sc.gantry.model_copy(update={"rail_clamps": True})})
    run = {"time": np.array([0.0, 0.05]), "wind_speed": np.array([10.0, 10.0])}
    played_ = state_channels(sc, {**run, "storm_pin": np.array([1.0, 0.0])})
    assert played_["storm_pin"].tolist() == [1.0, 0.0]  # the physics' pin, as it sheared
    (_, _, first), *_ = Emulator(state_channels(sc, run)).datagrams(0.0)
    values = proto.decode(first).values
    assert {
        k: values[k] for k in ("trolley_brake", "gantry_brake", "rail_clamps", "storm_pin")
    } == {
        "trolley_brake": 0.0,
        "gantry_brake": 1.0,
        "rail_clamps": 1.0,
        "storm_pin": 0.0,
    }
