"""The precomputed advice table: it agrees with the look-ahead and reads conservatively."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cranesense.advisory import AdviceTable, Conditions, LookAhead, build_table
from cranesense.advisory.table import mirrored, shipped_table, table_key

WINDS = (15.0, 25.0, 30.0)


@pytest.fixture(scope="module")
def light(crane):
    """A trolley under half the preset's mass: the limits bind on level rails."""
    return crane.with_values(
        trolley={"mass": 5000.0, "inertia_pitch": 6000.0, "inertia_roll": 5400.0}
    )


@pytest.fixture(scope="module")
def ahead(light) -> LookAhead:
    return LookAhead(light, seeds=range(2))


@pytest.fixture(scope="module")
def table(light, ahead) -> AdviceTable:
    return build_table(light, WINDS, (0.05,), (0.0,), (20000.0,), lookahead=ahead)


def conditions(v: float) -> Conditions:
    return Conditions(wind_speed=v, intensity=0.05, direction=0.0, payload_mass=20000.0)


def fields(x) -> np.ndarray:
    return np.array([x.max_trolley_torque, x.max_gantry_torque, x.max_speed])


def test_table_is_the_look_ahead_at_its_nodes(table, ahead):
    direct = ahead.advise_many([conditions(v) for v in WINDS])
    for k, v in enumerate(WINDS):
        node = table.lookup(v, 0.05, 0.0, 20000.0)
        raw = fields(direct[k])
        assert np.all(fields(node) <= raw + 1e-9)  # monotone envelope: never above
        if k == 0:
            assert np.allclose(fields(node), raw)
    # the light trolley's limits bind somewhere in this range
    assert fields(table.lookup(30.0, 0.05, 0.0, 20000.0)).min() < fields(direct[0]).min()


def test_between_nodes_the_table_is_conservative(table, ahead):
    direct = ahead.advise(conditions(20.0))
    assert np.all(fields(table.lookup(20.0, 0.05, 0.0, 20000.0)) <= fields(direct) + 1e-9)


def test_more_wind_or_a_larger_gate_never_allows_more(table):
    speeds = np.linspace(14.0, 30.0, 33)
    got = np.array([fields(table.lookup(v, 0.05, 0.0, 20000.0)) for v in speeds])
    assert np.all(np.diff(got, axis=0) <= 1e-9)
    by_area = np.array([fields(table.lookup(16.0, 0.05, 0.0, 20000.0, a)) for a in (1, 2, 4)])
    assert np.all(np.diff(by_area, axis=0) <= 1e-9)
    assert by_area[-1].sum() < by_area[0].sum()


def test_beyond_the_grid_there_is_no_advice(table):
    assert table.lookup(31.0, 0.05, 0.0, 20000.0).beyond
    assert table.lookup(20.0, 0.4, 0.0, 20000.0).beyond
    assert table.lookup(math.nan, 0.05, 0.0, 20000.0).beyond
    assert table.lookup(20.0, 0.05, 0.0, 20000.0).beyond is None


def test_save_and_load(tmp_path, table):
    back = AdviceTable.load(table.save(tmp_path / "t.npz"))
    assert back.key == table.key and back.seeds == 2
    assert np.array_equal(back.speed, table.speed)


def synthetic(mirror: bool) -> AdviceTable:
    w, i = np.array([0.0, 10.0, 20.0]), np.array([0.1, 0.3])
    d = np.radians([0.0, 90.0, 180.0] if mirror else [0.0, 90.0, 180.0, 270.0])
    m = np.array([0.0, 20000.0])
    shape = (w.size, i.size, d.size, m.size)
    torque = np.full(shape, 10000.0)
    torque[:, :, 1, :] = 4000.0  # across the rails
    torque[2] = np.minimum(torque[2], 6000.0)
    return AdviceTable(
        w, i, d, m, torque, torque * 5, torque / 2e4, np.ones(shape, bool), "x", mirror, 1
    )


def test_lookup_takes_the_worst_corner():
    t = synthetic(True)
    assert t.lookup(5.0, 0.1, 0.0, 0.0).max_trolley_torque == 10000.0
    assert t.lookup(15.0, 0.1, 0.0, 0.0).max_trolley_torque == 6000.0  # upper wind node
    assert t.lookup(5.0, 0.1, math.radians(30.0), 0.0).max_trolley_torque == 4000.0
    assert t.lookup(5.0, 0.1, math.radians(-90.0), 0.0).max_trolley_torque == 4000.0  # mirrored
    assert t.lookup(5.0, 0.1, math.radians(180.0), 0.0).max_trolley_torque == 10000.0
    assert t.lookup(5.0, 0.1, math.radians(360.0), 0.0).max_trolley_torque == 10000.0
    assert t.lookup(5.0, 0.1, math.radians(200.0), 0.0).max_trolley_torque == 4000.0  # 160 deg
    full = synthetic(False)
    assert full.lookup(5.0, 0.1, math.radians(300.0), 0.0).max_trolley_torque == 10000.0
    assert full.lookup(5.0, 0.1, math.radians(-90.0), 0.0).max_trolley_torque == 10000.0  # 270
    assert full.lookup(5.0, 0.1, math.radians(-45.0), 0.0).max_trolley_torque == 10000.0


def test_preset_is_mirrored_and_a_lopsided_trolley_is_not(crane):
    assert mirrored(crane)
    assert not mirrored(crane.with_values(trolley={"cm_offset_y": 0.1}))
    assert not mirrored(crane.with_values(trolley={"driven_wheels": ["RL"]}))


def test_shipped_table_matches_the_preset(crane):
    table = shipped_table(crane)
    assert table is not None, "src/cranesense/advisory/tables/hydropower-150t.npz is stale"
    assert table.key == table_key(crane)
    for f in (table.trolley_torque, table.gantry_torque, table.speed):
        assert np.all(np.diff(f, axis=0) <= 0) and np.all(np.diff(f, axis=1) <= 0)
    assert shipped_table(crane.with_values(trolley={"mass": 9000.0})) is None
    assert shipped_table(crane.with_values(safety={"wheel_load_warning": 0.05})) is None
    assert shipped_table(crane.with_values(advisory={"horizon": 5.0})) is None
    # the alarm's thresholds do not enter the table
    assert shipped_table(crane.with_values(advisory={"alarm_wind": 25.0})) is not None
    # nor the limits the look-ahead does not judge its runs by (the portal's, the storm's)
    assert shipped_table(crane.with_values(safety={"corner_load_alarm": 0.9})) is not None
    assert shipped_table(crane.with_values(safety={"brake_margin_warning": 2.0})) is not None


def test_the_look_ahead_judges_by_its_listed_limits_alone():
    """``holds`` reads no limit outside JUDGED_LIMITS, so leaving the others out of the key
    is safe (a limit it reads but the key lacks would keep a stale table)."""
    import ast
    import inspect

    from cranesense.advisory import lookahead

    tree = ast.parse(inspect.getsource(lookahead.holds))
    read = {
        n.attr
        for n in ast.walk(tree)
        if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "limits"
    }
    assert read == set(lookahead.JUDGED_LIMITS)
