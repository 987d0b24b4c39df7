"""Verdict ordering and the Assessment / Reason records."""

import dataclasses
import json
import math

import pytest

from cranesense.safety import Assessment, Reason, Verdict, assess_run, assess_sample, worst
from cranesense.spec import WHEELS

from .conftest import loads_with


def test_severity_order():
    assert [v.severity for v in Verdict] == [0, 1, 2, 3]
    assert Verdict.UNKNOWN.severity > Verdict.DANGER.severity > Verdict.WARNING.severity
    assert Verdict.SAFE.severity == 0
    assert all(Verdict.from_severity(v.severity) is v for v in Verdict)


def test_verdict_is_a_string():
    assert Verdict.DANGER == "DANGER"
    assert str(Verdict.WARNING) == "WARNING"
    assert Verdict("UNKNOWN") is Verdict.UNKNOWN
    assert json.dumps(Verdict.SAFE) == '"SAFE"'


def test_worst():
    assert worst([]) is Verdict.SAFE
    assert worst([Verdict.WARNING, Verdict.SAFE]) is Verdict.WARNING
    assert worst([Verdict.DANGER, Verdict.UNKNOWN, Verdict.SAFE]) is Verdict.UNKNOWN


def test_records_are_frozen(limits, nominal):
    a = assess_sample(loads_with(FL=0.25), 0.0, 0.0, nominal, limits)
    assert isinstance(a, Assessment)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.verdict = Verdict.SAFE
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.reasons[0].value = 0.0


def test_to_json_round_trips(limits, nominal):
    a = assess_sample(loads_with(FL=-1.0, FR=0.15), 0.02, 0.0, nominal, limits)
    data = a.to_json()
    back = json.loads(json.dumps(data, allow_nan=False))
    assert back == data
    for key in (
        "verdict", "nominal_wheel_load", "wheel_load_min", "wheel_load_change_max",
        "lateral_offset_max", "vertical_lift_max", "reasons", "worst_time", "state",
    ):  # fmt: skip
        assert key in back
    assert back["verdict"] == "DANGER"
    assert back["worst_time"] is None
    assert set(back["nominal_wheel_load"]) == set(WHEELS)
    assert back["wheel_load_min"]["FL"] == 0.0
    assert back["wheel_load_change_max"]["FR"] == pytest.approx(0.15)
    assert back["state"]["lateral_offset"] == 0.02
    assert back["state"]["wheel_loads"]["FL"] == 0.0
    reason_keys = {"criterion", "wheel", "verdict", "value", "limit", "message"}
    assert all(reason_keys <= set(r) for r in back["reasons"])
    lift = [r for r in back["reasons"] if r["criterion"] == "lift_off"]
    assert lift == [
        {
            "criterion": "lift_off",
            "wheel": "FL",
            "verdict": "DANGER",
            "value": 0.0,
            "limit": 0.0,
            "message": "FL wheel lifted off the rail (load 0 N)",
            "time": None,
        }
    ]


def test_to_json_of_invalid_data_is_strict_json(limits, nominal):
    loads = loads_with()
    loads["RR"] = math.nan
    data = assess_sample(loads, math.inf, 0.0, nominal, limits).to_json()
    text = json.dumps(data, allow_nan=False)  # raises on NaN / Infinity
    back = json.loads(text)
    assert back["verdict"] == "UNKNOWN"
    assert back["state"]["wheel_loads"]["RR"] is None
    assert back["state"]["lateral_offset"] is None


def test_run_to_json_has_worst_time(limits, nominal):
    import numpy as np

    t = np.array([0.0, 0.5, 1.0])
    loads = {w: np.full(3, 80_000.0) for w in WHEELS}
    loads["RL"][1] = 0.0
    a = assess_run(t, loads, np.zeros(3), np.zeros(3), nominal, limits)
    back = json.loads(json.dumps(a.to_json(), allow_nan=False))
    assert back["worst_time"] == 0.5
    assert {r["criterion"] for r in back["reasons"]} == {"lift_off", "wheel_load_alarm"}
    assert all(r["time"] == 0.5 for r in back["reasons"])


def test_reason_fields():
    r = Reason("lateral_offset", None, Verdict.DANGER, 0.02, 0.01, "lateral offset too large")
    assert r.time is None
    assert r.to_json()["verdict"] == "DANGER"
    assert r == Reason(
        "lateral_offset", None, Verdict.DANGER, 0.02, 0.01, "lateral offset too large"
    )
