"""Shared fixtures: the preset crane, cranes without aerodynamic or friction losses, and a tiny
surrogate at the plant's 50 Hz model rate (fusion and service tests)."""

from __future__ import annotations

import pytest

from cranesense.spec import CraneSpec, load_crane


@pytest.fixture(scope="session")
def crane() -> CraneSpec:
    return load_crane("hydropower-150t")


@pytest.fixture(scope="session")
def still_crane(crane: CraneSpec) -> CraneSpec:
    """The preset with no aerodynamic area on the hoisted load (an undamped pendulum), on brakes
    that hold whatever the swing pulls (the closed forms hang the load from a fixed point)."""
    return crane.with_values(
        hoist={"lifting_beam_area_x": 0.0, "lifting_beam_area_y": 0.0},
        gate={"area_x": 0.0, "area_y": 0.0},
        trolley={"adhesion": 10.0, "sliding_friction": 10.0},
        gantry={"adhesion": 10.0, "sliding_friction": 10.0},
    )


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    from cranesense.surrogate import FEATURE_SETS, OUTPUTS, SurrogateRegressor, read_dataset
    from tests.surrogate.datasets import PAPER_BOUNDS, lhs, write_dataset

    folder = tmp_path_factory.mktemp("fusion-data") / "lhs6"
    write_dataset(folder, lhs(6, PAPER_BOUNDS, seed=3), duration=3.0, output_rate=50.0)
    data = read_dataset(folder, (*FEATURE_SETS["table1"], *OUTPUTS))
    return SurrogateRegressor(
        lstm_size=8, gru_size=4, batch_size=4, chunk_length=50, n_threads=1, max_iter=4, seed=1
    ).fit(data)
