"""The trolley's start position as a design factor, and the portal's channels in a dataset."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cranesense.doe.dataset import generate_dataset
from cranesense.doe.designs import lhs_design, make_design
from cranesense.doe.runner import GANTRY_CHANNELS, ChunkTask, RunOptions, point_scenario, run_chunk
from cranesense.doe.space import default_ranges, parse_range
from cranesense.physics.simulation import payload_mass

CORNERS = ("gantry_load_A1", "gantry_load_A2", "gantry_load_B1", "gantry_load_B2")
STILL = RunOptions(duration=1.0, output_rate=10.0, turbulence="none")


def test_default_range_lies_within_the_girders_travel(crane):
    r = default_ranges(crane)["trolley_position"]
    low, high = crane.trolley.travel_range
    assert low <= r.low < r.high <= high
    unbounded = crane.with_values(trolley={"travel_range": None})
    assert default_ranges(unbounded)["trolley_position"].fixed
    name, given = parse_range("trolley_position=-3:2m")
    assert name == "trolley_position" and (given.low, given.high) == (-3.0, 2.0)


def test_lhs_samples_the_position_in_range_and_the_paper_keeps_mid_span(crane):
    r = default_ranges(crane)["trolley_position"]
    d = make_design("lhs", crane, runs=20, seed=4)
    x = d.points["trolley_position"]
    assert np.all((x >= r.low) & (x <= r.high)) and "trolley_position" in d.varying()
    strata = np.minimum(np.floor((x - r.low) / (r.high - r.low) * 20).astype(int), 19)
    assert sorted(strata.tolist()) == list(range(20))
    paper = make_design("paper", crane)
    assert np.all(paper.points["trolley_position"] == 0.0)
    # ranges from before the factor existed hold the trolley at mid-span
    older = {k: v for k, v in default_ranges(crane).items() if k != "trolley_position"}
    assert np.all(lhs_design(5, older, seed=1).points["trolley_position"] == 0.0)


def test_the_position_reaches_the_simulation_as_p_e_over_span(crane):
    """At rest in still air, moving the trolley with its load by ``e`` moves ``P e / span``
    from rail A to rail B (P: trolley and hoisted weight), half on each corner."""
    positions = (-4.0, 0.0, 3.0)
    points = tuple(
        {
            "trolley_torque": 0.0,
            "payload_mass": 20000.0,
            "wind_speed": 0.0,
            "wind_direction": 0.0,
            "seed": 1,
            "rope_length": 12.0,
            "trolley_position": e,
        }
        for e in positions
    )
    for run, (e, point) in enumerate(zip(positions, points, strict=True)):
        assert point_scenario(run, point, STILL).trolley.position0 == e
    result = run_chunk(ChunkTask((0, 1, 2), points, crane, "reduced", STILL))
    table = pa.ipc.open_file(pa.BufferReader(result.data)).read_all()
    runs = table.column("run").to_numpy()
    first = {c: table.column(c).to_numpy()[np.r_[0, np.flatnonzero(np.diff(runs)) + 1]]
             for c in (*CORNERS, "trolley_x")}  # fmt: skip
    np.testing.assert_allclose(first["trolley_x"], positions, atol=1e-9)
    sc = point_scenario(0, points[0], STILL)
    p = (crane.trolley.mass + payload_mass(crane, sc)) * crane.environment.gravity
    weight = first["gantry_load_A1"] + first["gantry_load_A2"]
    weight = weight + first["gantry_load_B1"] + first["gantry_load_B2"]
    rail_b = first["gantry_load_B1"] + first["gantry_load_B2"]
    shift = rail_b - rail_b[1]
    want = p * np.array(positions) / crane.gantry.span
    # 5%: the tolerance; the weight stays put to 0.5%
    np.testing.assert_allclose(shift[[0, 2]], want[[0, 2]], rtol=0.05)
    np.testing.assert_allclose(weight, weight[1], rtol=5e-3)
    half = first["gantry_load_B1"] - first["gantry_load_B1"][1]
    np.testing.assert_allclose(half[[0, 2]], want[[0, 2]] / 2, rtol=0.05)


@pytest.fixture(scope="module")
def portal_dataset(tmp_path_factory, crane):
    design = make_design("lhs", crane, runs=4, seed=2)
    out = tmp_path_factory.mktemp("portal") / "ds"
    generate_dataset(out, design, crane, options=RunOptions(duration=1.0, output_rate=10.0))
    return out, design


def test_the_dataset_has_the_portals_channels_and_the_position(portal_dataset):
    out, design = portal_dataset
    manifest = json.loads((out / "manifest.json").read_text())
    ts = pq.read_table(out / "timeseries.parquet")
    assert set(GANTRY_CHANNELS) <= set(ts.column_names)
    assert {*CORNERS, "stability_margin", "gantry_tilt_x"} <= set(manifest["output_channels"])
    assert "trolley_position" in manifest["factors"]
    dp = pq.read_table(out / "design.parquet")
    np.testing.assert_array_equal(
        dp.column("trolley_position").to_numpy(), design.points["trolley_position"]
    )
    # each run's trolley starts where its design point puts it
    runs, x = ts.column("run").to_numpy(), ts.column("trolley_x").to_numpy()
    starts = x[np.r_[0, np.flatnonzero(np.diff(runs)) + 1]]
    np.testing.assert_allclose(starts, design.points["trolley_position"], atol=1e-9)
    assert np.all(ts.column("gantry_load_A1").to_numpy() > 0.0)
