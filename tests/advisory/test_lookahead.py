"""The look-ahead advisor: the advised torque holds, 20% more does not (where the limit binds)."""

from __future__ import annotations

import pytest

from cranesense.advisory import LookAhead
from cranesense.advisory.lookahead import _bracket

FRESH = range(100, 104)
"""Gust realizations the advice never saw."""


@pytest.fixture(scope="module")
def ahead(crane) -> LookAhead:
    return LookAhead(crane, refine=2, seeds=range(4))


@pytest.fixture(scope="module")
def advice(ahead, settled):
    return ahead.advise(settled)


def test_limit_binds_below_the_drive_maximum(advice, crane):
    assert advice.safe_at_rest
    assert 0.0 < advice.max_trolley_torque < crane.advisory.trolley_torque_max
    # refined to within a sixteenth of the coarse step
    step = crane.advisory.trolley_torque_max / 4
    assert (
        next(t for t, s in advice.trolley if t > advice.max_trolley_torque)
        - (advice.max_trolley_torque)
        <= step / 16 + 1e-9
    )


def test_advised_torque_holds_in_fresh_gust_realizations(ahead, advice, settled, crane):
    share = ahead.held_share(settled, trolley_torque=advice.max_trolley_torque, seeds=FRESH)
    assert share >= crane.advisory.probability


def test_twenty_percent_more_torque_violates(ahead, advice, settled, crane):
    share = ahead.held_share(settled, trolley_torque=1.2 * advice.max_trolley_torque)
    assert share < crane.advisory.probability


def test_paper_hazard_torque_beyond_the_adhesion_limit_changes_nothing(ahead, paper_hazard):
    # the drive is adhesion-limited near 8,400 N*m: more torque cannot unload the wheels more,
    # so "20% above the advised torque violates" cannot hold there (docs/advisory.md)
    top = ahead.settings.trolley_torque_max
    assert ahead.held_share(paper_hazard, top, seeds=range(2)) == ahead.held_share(
        paper_hazard, 1.2 * top, seeds=range(2)
    )


def test_more_wind_never_allows_more_torque(ahead, settled):
    from dataclasses import replace

    winds = (10.0, 20.0, 30.0)
    got = ahead.advise_many([replace(settled, wind_speed=v) for v in winds])
    torques = [a.max_trolley_torque for a in got]
    assert torques == sorted(torques, reverse=True)
    assert torques[0] > torques[-1]


def test_steady_swing_leans_downwind(ahead, paper_hazard):
    theta, phi = ahead.steady_swing(paper_hazard)
    assert 0.05 < theta < 0.3  # 31 kN on 21.5 t: about 8 degrees
    assert phi == pytest.approx(0.0)


def test_bracket_stops_at_the_first_failure():
    seen = {0.0: 1.0, 1.0: 1.0, 2.0: 0.5, 3.0: 1.0}
    assert _bracket(seen, 0.9, None) == (1.0, 2.0)
    assert _bracket({0.0: 0.0, 1.0: 1.0}, 0.9, None) == (0.0, None)
    assert _bracket({0.5: 0.0}, 0.9, 0.0) == (0.0, 0.5)
    assert _bracket({0.5: 1.0}, 0.9, 0.0) == (0.5, None)
