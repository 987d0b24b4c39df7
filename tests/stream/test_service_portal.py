"""The service judges the portal live: the light portal in a storm across the rails, played
through the emulator, is DANGER with its windward corners lifted (HTTP, verdict datagrams,
Prometheus, the store); an older sender without the portal's channels is judged as before."""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import numpy as np
import pytest

from cranesense.fusion.plant import plant_channels
from cranesense.safety.stability import overturning_wind_speed
from cranesense.scenario import storm_ramp
from cranesense.spec import load_crane
from cranesense.store.database import SQLiteStore, VerdictRow
from cranesense.stream import protocol as proto
from cranesense.stream.emulator import Emulator, state_channels
from cranesense.stream.portal import CORNER_CHANNELS, GIRDER_WIND, PORTAL_COLUMNS, portal_channels
from cranesense.stream.service import VERDICT_COLUMNS
from tests.stream.test_service import get_json, start, stop
from tests.stream.test_service_storm import NominalSurrogate

LIGHT = Path(__file__).parents[2] / "docs" / "cranes" / "light-portal.toml"
TOP = 32.0  # m/s at the end of the ramp: beyond the light portal's ~25 m/s tipping wind
RAMP = 40.0  # s


@pytest.fixture(scope="module")
def light():
    return load_crane(LIGHT)


@pytest.fixture(scope="module")
def storm(light):
    """The light portal parked on its brakes, empty beam, a wind ramp across the rails."""
    sc = storm_ramp("trolley", TOP, RAMP, payload_mass=0.0, output_rate=20.0)
    return portal_channels(light, state_channels(sc, plant_channels(sc, light)))


def test_the_emulator_sends_the_corner_loads_only_where_the_crane_has_a_portal(light, storm):
    assert {*CORNER_CHANNELS, GIRDER_WIND} <= set(Emulator(storm)._frames[0])
    preset_less = light.model_copy(
        update={"gantry": light.gantry.model_copy(update={"span": None})}
    )
    assert not preset_less.gantry.has_portal
    plain = portal_channels(preset_less, storm)
    sent = set(Emulator(plain)._frames[0])
    assert not sent & {*CORNER_CHANNELS, GIRDER_WIND}
    # the run's NaN channels of a crane without a portal are never sent
    nan_run = {**plain, "gantry_load_A1": np.full(plain["time"].size, np.nan)}
    assert "gantry_load_A1" not in Emulator(nan_run)._frames[0]


def test_a_light_portal_storm_is_danger_by_corner_lift_off(tmp_path, light, storm):
    older = {k: v for k, v in storm.items() if k not in (*CORNER_CHANNELS, GIRDER_WIND)}

    async def main():
        service, store, collector, transport = await start(tmp_path, light, NominalSurrogate(light))
        try:
            await asyncio.gather(
                Emulator(storm, rate=50.0, crane_ids=[5]).play(service.listen_address, speed=10.0),
                Emulator(older, rate=50.0, crane_ids=[6]).play(service.listen_address, speed=10.0),
            )
            await asyncio.sleep(0.1)
            card = (await get_json(service, "/cranes/5"))[1]
            plain = (await get_json(service, "/cranes/6"))[1]
            metrics = (await get_json(service, "/metrics"))[1]
        finally:
            await stop(service, store, transport)
        return card, plain, metrics, collector

    card, plain, metrics, collector = asyncio.run(main())
    with SQLiteStore(tmp_path / "svc.db") as store:
        rows = store.verdicts(5)
        older_rows = store.verdicts(6)
        samples = store.samples(5)
    assert len(rows) > 0.5 * RAMP * 50  # the model's 50 Hz, less the start

    # the windward rail's corners (A, the wind blowing towards +x) lift at the tipping wind
    lifted = [r for r in rows if "corner_lift_off" in r["criteria"]]
    assert lifted and all(r["verdict"] == "DANGER" for r in lifted)
    reasons = " ".join(r["reasons"] for r in lifted)
    assert "gantry corner A1 lifted off" in reasons and "gantry corner A2 lifted off" in reasons
    assert "B1 lifted" not in reasons and "B2 lifted" not in reasons
    # ... at the statics' tipping wind: the girder wind of the last sample received before
    # the first lift-off verdict (a corner counts lifted below 5% of its static load, at about
    # sqrt(0.95) of that wind; the ramp's sway and the verdict's latency add a little)
    hoisted = light.hoist.lifting_beam_mass
    v_tip = overturning_wind_speed(light, "x", 0.0, hoisted)
    before = [s for s in samples if s["received_time"] <= lifted[0]["time"]]
    assert 0.9 * v_tip <= before[-1][GIRDER_WIND] <= 1.05 * v_tip
    # the margin warns before the corners lift, and the calm start is SAFE
    margins = np.array([r["stability_margin"] for r in rows], dtype=float)
    assert np.nanmin(margins) <= light.safety.stability_margin_alarm
    warned = [r for r in rows if "stability_margin" in r["criteria"]]
    assert warned and warned[0]["time"] < lifted[0]["time"]
    assert rows[0]["verdict"] == "SAFE" and "corner" not in rows[0]["criteria"]
    assert margins[0] == pytest.approx(100.0)  # nothing overturning: the cap

    # HTTP: the portal object the live page reads, with the verdict and its reasons
    assert card["verdict"] == "DANGER" and "corner_lift_off" in card["criteria"]
    portal = card["portal"]
    assert set(portal["lifted"]) == {"A1", "A2"}
    assert portal["span"] == light.gantry.span
    # the trolley's last position sent (its brakes let it creep in the storm)
    assert portal["trolley_x"] == pytest.approx(float(storm["trolley_x"][-1]), abs=1e-5)
    assert portal["stability_margin"] <= 1.0 and portal["stability_margin_from"] == "corner_loads"
    assert portal["corner_load_change"]["B1"] > light.safety.corner_load_alarm  # leeward: more
    assert set(portal["corner_loads"]) == {"A1", "A2", "B1", "B2"}

    # the older sender: no portal judged, the trolley's storm criteria as before
    assert "portal" not in plain
    assert not {c for r in older_rows for c in r["criteria"].split(",")} & set(proto.CRITERIA[13:])
    assert all(r["stability_margin"] is None for r in older_rows)  # NaN is stored as NULL
    assert any("brake_margin" in r["criteria"] for r in older_rows)

    # verdict datagrams carry the corner criteria's bits and the portal's values
    msgs = [m for m in collector.messages if isinstance(m, proto.VerdictMessage)]
    # (any corner criterion: on a loaded machine the collector may miss a burst of verdicts)
    sent = [m for m in msgs if m.crane_id == 5 and set(m.criteria) & set(proto.CRITERIA[13:])]
    assert sent and all(m.verdict is not proto.Verdict.SAFE for m in sent)
    for m in sent:
        if "corner_lift_off" in m.criteria:
            assert (
                m.verdict is proto.Verdict.DANGER
                and m.indicators["gantry_load_A1"] < 0.05 * (m.indicators["gantry_load_B1"])
            )

    # Prometheus counts each corner criterion
    counted = dict(re.findall(r'cranesense_criteria_total\{criterion="(\w+)"\} (\S+)', metrics))
    for name in ("corner_lift_off", "stability_margin", "corner_load_alarm"):
        assert float(counted[name]) > 0, name


def test_an_older_database_gains_the_portal_columns(tmp_path):
    before = [c for c in VERDICT_COLUMNS if c not in PORTAL_COLUMNS]
    with SQLiteStore(tmp_path / "old.db", ["wind_speed"], before) as store:
        store.add_verdicts([VerdictRow(1, 1.0, "SAFE", (), 1, {"gust": 3.0}, [])])
    with SQLiteStore(tmp_path / "old.db", ["wind_speed"], list(VERDICT_COLUMNS)) as store:
        store.add_verdicts(
            [
                VerdictRow(
                    1, 2.0, "DANGER", ("corner_lift_off",), 1,
                    {"gantry_load_A1": 0.0, "stability_margin": 0.95}, ["corner A1 lifted off"],
                )
            ]
        )  # fmt: skip
        store.flush()
        old, new = store.verdicts(1)
    assert old["gust"] == 3.0 and old["stability_margin"] is None
    assert new["stability_margin"] == pytest.approx(0.95) and new["gantry_load_A1"] == 0.0
    assert new["criteria"] == "corner_lift_off"
