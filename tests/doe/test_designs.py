"""The paper's full factorial and the Latin hypercube."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cranesense.doe.designs import lhs_design, make_design, paper_design
from cranesense.doe.space import FACTOR_NAMES, DesignError, Range, default_ranges


def test_paper_design_is_the_48_point_factorial():
    d = paper_design(seed=3)
    assert len(d) == 48
    got = set(
        zip(
            d.points["trolley_torque"],
            d.points["payload_mass"],
            d.points["wind_speed"],
            strict=True,
        )
    )
    want = set(
        itertools.product(
            [7500.0, 10000.0, 13000.0],
            [0.0, 20000.0],
            [9.2, 12.3, 15.5, 19.0, 22.5, 26.5, 30.5, 35.0],
        )
    )
    assert got == want
    assert np.all(d.points["wind_direction"] == 0.0)
    assert np.all(d.points["rope_length"] == 12.0)
    # every run has its own gusts
    assert np.unique(d.points["seed"]).size == 48
    assert d.varying() == ["trolley_torque", "payload_mass", "wind_speed"]


def test_paper_design_takes_fixed_values_only():
    d = paper_design(ranges={"rope_length": Range(9.0, 9.0)})
    assert np.all(d.points["rope_length"] == 9.0)
    with pytest.raises(DesignError, match="one value"):
        paper_design(ranges={"rope_length": Range(9.0, 10.0)})
    with pytest.raises(DesignError, match="by its levels"):
        paper_design(ranges={"wind_speed": Range(9.0, 9.0)})


@pytest.mark.parametrize("n", [1, 7, 50])
def test_lhs_has_one_point_per_stratum_in_range(crane, n):
    ranges = default_ranges(crane)
    d = lhs_design(n, ranges, seed=11)
    assert len(d) == n
    for name in FACTOR_NAMES:
        r = ranges[name]
        x = d.points[name]
        assert np.all((x >= r.low) & (x <= r.high)), name
        strata = np.minimum(np.floor((x - r.low) / (r.high - r.low) * n).astype(int), n - 1)
        assert sorted(strata.tolist()) == list(range(n)), name


def test_lhs_is_reproducible_and_seeded(crane):
    ranges = default_ranges(crane)
    a, b = lhs_design(20, ranges, seed=5), lhs_design(20, ranges, seed=5)
    c = lhs_design(20, ranges, seed=6)
    for name in (*FACTOR_NAMES, "seed"):
        np.testing.assert_array_equal(a.points[name], b.points[name])
    assert a.digest() == b.digest() != c.digest()
    assert not np.array_equal(a.points["wind_speed"], c.points["wind_speed"])


def test_lhs_holds_a_fixed_factor(crane):
    ranges = default_ranges(crane) | {"rope_length": Range(10.0, 10.0)}
    d = lhs_design(9, ranges, seed=0)
    assert np.all(d.points["rope_length"] == 10.0)
    assert "rope_length" not in d.varying()


def test_lhs_space_filling_beats_a_plain_hypercube(crane):
    from scipy.stats import qmc

    ranges = default_ranges(crane)
    d = lhs_design(40, ranges, seed=2)
    unit = np.column_stack(
        [(d.points[k] - ranges[k].low) / (ranges[k].high - ranges[k].low) for k in FACTOR_NAMES]
    )
    plain = qmc.LatinHypercube(d=5, rng=np.random.default_rng(2)).random(40)
    assert qmc.discrepancy(unit) < qmc.discrepancy(plain)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("lhs", 0), "at least one run"),
        (("lhs", -3), "at least one run"),
        (("lhs", None), "needs --runs"),
        (("paper", 10), "48 runs"),
        (("sobol", 10), "unknown design 'sobol'"),
    ],
)
def test_make_design_errors(crane, args, needle):
    with pytest.raises(DesignError) as info:
        make_design(args[0], crane, runs=args[1])
    assert needle in str(info.value)


def test_make_design_applies_ranges(crane):
    d = make_design("lhs", crane, runs=5, seed=1, ranges=["wind_speed=20:21"])
    assert np.all((d.points["wind_speed"] >= 20) & (d.points["wind_speed"] <= 21))
    assert len(make_design("paper", crane)) == 48 == len(make_design("paper", crane, runs=48))
