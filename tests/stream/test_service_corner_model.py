"""The service with a surrogate that has the portal's corner loads among its outputs."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from cranesense.fusion.plant import plant_channels
from cranesense.fusion.surrogate_estimator import SurrogateEstimator
from cranesense.spec import load_scenario
from cranesense.store.database import SQLiteStore
from cranesense.stream.emulator import Emulator
from cranesense.surrogate import (
    CORNER_OUTPUTS,
    FEATURE_SETS,
    OUTPUTS,
    SurrogateRegressor,
    read_dataset,
)
from tests.stream.test_service import FAST, start, stop
from tests.surrogate.datasets import PAPER_BOUNDS, lhs, write_dataset


@pytest.fixture(scope="module")
def corner_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("corner-data") / "lhs6"
    write_dataset(folder, lhs(6, PAPER_BOUNDS, seed=3), duration=3.0, output_rate=50.0)
    data = read_dataset(folder, (*FEATURE_SETS["table1x"], *OUTPUTS), optional=CORNER_OUTPUTS)
    return SurrogateRegressor(
        features="table1x", lstm_size=8, gru_size=4, batch_size=4, n_threads=1, max_iter=4, seed=1
    ).fit(data)


def test_a_model_with_corner_outputs_is_judged_on_its_wheel_loads(tmp_path, crane, corner_model):
    assert corner_model.outputs_ == (*OUTPUTS, *CORNER_OUTPUTS)
    calm = plant_channels(load_scenario("calm").replace(duration=3.0))
    # a crane without corner load cells: the portal is not judged, the model still is
    bare = {k: v for k, v in calm.items() if not k.startswith("gantry_load")}

    async def main():
        service, store, _, transport = await start(
            tmp_path, crane, estimator=SurrogateEstimator(corner_model)
        )
        try:
            await asyncio.gather(
                Emulator(calm, crane_ids=[1]).play(service.listen_address, FAST),
                Emulator(bare, crane_ids=[2]).play(service.listen_address, FAST),
            )
            await asyncio.sleep(0.05)
        finally:
            await stop(service, store, transport)

    asyncio.run(main())
    with SQLiteStore(tmp_path / "svc.db") as store:
        verdicts = {cid: store.verdicts(cid) for cid in (1, 2)}
    for cid, rows in verdicts.items():
        judged = [v for v in rows if v["verdict"] != "UNKNOWN"]
        assert len(judged) > 0.8 * len(rows), cid
        assert not any("model_failed" in v["criteria"] for v in rows), cid
        assert all(np.isfinite(v["wheel_load_FL"]) for v in judged), cid
    # the measured corner loads are the ones stored where the crane sends them
    sent = calm["gantry_load_A1"]
    stored = [v["gantry_load_A1"] for v in verdicts[1] if v["verdict"] != "UNKNOWN"]
    assert min(sent) - 1.0 <= min(stored) and max(stored) <= max(sent) + 1.0
    # and none where it does not: the model's estimate is not stored as a reading
    assert all(v["gantry_load_A1"] is None for v in verdicts[2]), verdicts[2][-1]
