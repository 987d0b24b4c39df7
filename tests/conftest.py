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
def fusion_dataset(tmp_path_factory):
    """Six short hypercube runs at 50 Hz, the corner loads among their channels."""
    from tests.surrogate.datasets import PAPER_BOUNDS, lhs, write_dataset

    folder = tmp_path_factory.mktemp("fusion-data") / "lhs6"
    write_dataset(folder, lhs(6, PAPER_BOUNDS, seed=3), duration=3.0, output_rate=50.0)
    return folder


@pytest.fixture(scope="session")
def tiny_model(fusion_dataset):
    from cranesense.surrogate import FEATURE_SETS, OUTPUTS, SurrogateRegressor, read_dataset

    data = read_dataset(fusion_dataset, (*FEATURE_SETS["table1"], *OUTPUTS))
    return SurrogateRegressor(
        lstm_size=8, gru_size=4, batch_size=4, chunk_length=50, n_threads=1, max_iter=4, seed=1
    ).fit(data)


@pytest.fixture(scope="session")
def tiny_corner_model(fusion_dataset):
    """:func:`tiny_model` with the portal's corner loads after its six outputs (ten outputs),
    the trolley's position among its inputs (``table1x``) and the portal's sway inputs."""
    from cranesense.surrogate import (
        CORNER_OUTPUTS,
        FEATURE_SETS,
        OUTPUTS,
        SurrogateRegressor,
        read_dataset,
    )

    data = read_dataset(
        fusion_dataset, (*FEATURE_SETS["table1x"], *OUTPUTS), optional=CORNER_OUTPUTS
    )
    model = SurrogateRegressor(
        features="table1x",
        lstm_size=8,
        gru_size=4,
        batch_size=4,
        chunk_length=50,
        n_threads=1,
        max_iter=4,
        seed=1,
    ).fit(data)
    assert model.outputs_ == (*OUTPUTS, *CORNER_OUTPUTS)
    assert model.features_[-1] == "trolley_x" and model.sway_ is not None
    return model


@pytest.fixture
def cli_error(capsys):
    """Run the console script's command line in this process and return its one error line.

    Asserts the usage-error exit code (2) and that stderr holds exactly one ``error:`` line
    (the real process's behaviour is held by ``tests/cli/test_errors.py``; in-process the
    command line costs no interpreter start-up and torch import per case).
    """
    from cranesense.cli.main import app

    def run(args: list[str]) -> str:
        capsys.readouterr()
        with pytest.raises(SystemExit) as exit_:
            app(args, prog_name="cranesense")
        err = capsys.readouterr().err
        assert exit_.value.code == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), (args, err)
        assert "Traceback" not in err
        return lines[0]

    return run
