"""The service's portal judge on single samples: the same criteria as ``judge_corners``, the
trolley's position required for what depends on it, and the girder-wind margin."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cranesense.safety import Verdict
from cranesense.safety.portal_live import judge_corners
from cranesense.safety.stability import overturning_wind_speed, static_corner_loads
from cranesense.spec import CORNERS, load_crane
from cranesense.stream.portal import CORNER_CHANNELS, GIRDER_WIND, PortalJudge

LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"
BEAM = 1500.0  # kg: the light crane's lifting beam alone


@pytest.fixture(scope="module")
def light():
    return load_crane(LIGHT)


def sample(loads: dict[str, float], **more: float) -> dict[str, float]:
    return {f"gantry_load_{c}": v for c, v in loads.items()} | more


def test_the_screen_never_hides_what_judge_corners_finds(light):
    judge = PortalJudge(light)
    rng = np.random.default_rng(3)
    fired = 0
    for _ in range(400):
        x = float(rng.uniform(-2.0, 2.0))
        mass = float(rng.choice([BEAM, BEAM + 20000.0]))
        nominal = static_corner_loads(light, x, mass)
        # changes around the 10% and 20% limits, and corners near lift-off
        loads = {c: nominal[c] * float(rng.choice([*[1.0] * 6, 0.0, 0.05])) for c in CORNERS}
        loads = {c: v * (1 + float(rng.normal(0, 0.05))) for c, v in loads.items()}
        got = judge.judge(sample(loads, trolley_x=x), mass)
        want = judge_corners(light, loads, x, mass)
        assert got.criteria == want.criteria and got.verdict is want.verdict
        assert got.indicators["stability_margin"] == pytest.approx(want.stability_margin, rel=1e-9)
        for c in CORNERS:
            assert got.portal["corner_load_change"][c] == pytest.approx(
                want.corner_load_change[c], rel=1e-9, abs=1e-12
            )
        fired += bool(want.criteria)
    assert 50 < fired < 390  # both sides of the limits were tried


def test_without_the_trolley_position_only_lift_off_is_judged(light):
    judge = PortalJudge(light)
    nominal = static_corner_loads(light, 0.0, BEAM)
    heavy = {**nominal, "B1": 1.5 * nominal["B1"]}
    out = judge.judge(sample(heavy), BEAM)
    assert out.verdict is Verdict.SAFE and out.criteria == ()
    assert math.isnan(out.indicators["stability_margin"]) and out.portal["trolley_x"] is None
    out = judge.judge(sample({**heavy, "A1": 0.0}), BEAM)
    assert out.verdict is Verdict.DANGER and out.criteria == ("corner_lift_off",)
    assert out.portal["lifted"] == ["A1"] and out.messages == ["gantry corner A1 lifted off"]


def test_the_girder_wind_gives_the_statics_margin_without_load_cells(light):
    judge = PortalJudge(light)
    v_tip = overturning_wind_speed(light, "x", 0.0, BEAM)
    calm = judge.judge({GIRDER_WIND: 5.0, "wind_direction": 0.0, "trolley_x": 0.0}, BEAM)
    assert calm.verdict is Verdict.SAFE and calm.portal["stability_margin_from"] == "girder_wind"
    assert calm.indicators["stability_margin"] == pytest.approx((v_tip / 5.0) ** 2, rel=1e-6)
    tipping = {GIRDER_WIND: 1.01 * v_tip, "wind_direction": 0.0, "trolley_x": 0.0}
    out = judge.judge(tipping, BEAM)
    assert out.verdict is Verdict.DANGER and out.criteria == ("stability_margin",)
    warn = judge.judge({**tipping, GIRDER_WIND: 0.97 * v_tip}, BEAM)
    assert warn.verdict is Verdict.WARNING
    # along the rails the portal is wider (5 m base against a smaller area): safer
    along = judge.judge({**tipping, "wind_direction": math.pi / 2}, BEAM)
    assert along.indicators["stability_margin"] > 1.0
    # no direction sent: the worst of the four
    worst = judge.judge({GIRDER_WIND: 1.01 * v_tip, "trolley_x": 0.0}, BEAM)
    assert worst.verdict is Verdict.DANGER
    # without the trolley's position the margin is not worked out
    assert judge.judge({GIRDER_WIND: 40.0}, BEAM).criteria == ()


def test_nothing_is_judged_without_a_portal_or_its_channels(light):
    assert PortalJudge(light).judge({"wind_speed": 30.0, "trolley_x": 0.0}, BEAM) is None
    flat = light.model_copy(update={"gantry": light.gantry.model_copy(update={"span": None})})
    loads = sample(dict.fromkeys(CORNERS, 0.0), trolley_x=0.0)
    assert PortalJudge(flat).judge(loads, BEAM) is None
    assert set(CORNER_CHANNELS) <= set(loads)


def test_the_batch_judges_every_crane_as_one_by_one(light):
    # quiet cranes (the array screen), cranes near a limit, lifted corners, a missing corner,
    # no trolley position, the girder wind alone and no portal channel, in one batch
    judge = PortalJudge(light)
    rng = np.random.default_rng(11)
    values, masses = [], []
    for k in range(300):
        x = float(rng.uniform(-2.0, 2.0))
        mass = float(rng.choice([BEAM, BEAM + 20000.0]))
        nominal = static_corner_loads(light, x, mass)
        factor = [1.0] * 8 + [0.0, 0.05, 1.15, 1.25]
        loads = {c: nominal[c] * float(rng.choice(factor)) for c in CORNERS}
        loads = {c: v * (1 + float(rng.normal(0, 0.02))) for c, v in loads.items()}
        kind = k % 10
        if kind == 7:
            loads.pop("B2")
        v = sample(loads) if kind == 8 else sample(loads, trolley_x=x)
        if kind == 9:
            v = {GIRDER_WIND: float(rng.uniform(0, 40)), "trolley_x": x} if k % 20 else {}
        values.append(v)
        masses.append(mass)
    got = judge.judge_batch(values, masses)
    want = [judge.judge(v, m) for v, m in zip(values, masses, strict=True)]
    assert len(got) == len(want)
    quiet = 0
    for g, w in zip(got, want, strict=True):
        if w is None:
            assert g is None
            continue
        assert (g.verdict, g.criteria, g.messages) == (w.verdict, w.criteria, w.messages)
        assert g.indicators.keys() == w.indicators.keys()
        for name, value in w.indicators.items():
            assert g.indicators[name] == pytest.approx(value, rel=1e-12, abs=1e-9, nan_ok=True)
        assert g.portal.keys() == w.portal.keys()
        assert g.portal["lifted"] == w.portal["lifted"]
        assert g.portal["stability_margin_from"] == w.portal["stability_margin_from"]
        for c, value in w.portal["corner_load_change"].items():
            assert g.portal["corner_load_change"][c] == pytest.approx(value, abs=1e-12)
        quiet += not w.criteria
    assert 50 < quiet < 290  # both the screen's quick path and the full judgement ran
    flat = light.model_copy(update={"gantry": light.gantry.model_copy(update={"span": None})})
    assert PortalJudge(flat).judge_batch(values[:3], masses[:3]) == [None] * 3
