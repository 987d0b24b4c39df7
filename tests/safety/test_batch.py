"""The service's batch criteria agree with assess_sample, crane by crane."""

from __future__ import annotations

import numpy as np

from cranesense.safety import assess_sample
from cranesense.safety.batch import assess_batch
from cranesense.spec import WHEELS, load_crane


def test_batch_matches_assess_sample_on_random_states():
    limits = load_crane().safety
    rng = np.random.default_rng(4)
    n = 400
    nominal = rng.uniform(30e3, 90e3, (n, 4))
    loads = nominal * rng.uniform(0.7, 1.3, (n, 4))
    loads[rng.random((n, 4)) < 0.05] = 0.0
    loads[rng.random((n, 4)) < 0.01] = np.nan
    lat = rng.normal(0, 0.006, n)
    lift = np.abs(rng.normal(0, 0.0004, n))
    batch = assess_batch(loads, lat, lift, nominal, limits)
    for i in range(n):
        one = assess_sample(
            dict(zip(WHEELS, loads[i], strict=True)),
            lat[i],
            lift[i],
            dict(zip(WHEELS, nominal[i], strict=True)),
            limits,
        )
        verdict, criteria, messages = batch[i]
        assert verdict is one.verdict
        assert set(criteria) == {r.criterion for r in one.reasons}
        assert len(messages) >= len(criteria)
    verdicts = {v for v, _, _ in batch}
    assert len(verdicts) == 4  # the sample covers every verdict


def test_lift_off_is_named_first():
    limits = load_crane().safety
    nominal = np.full((1, 4), 80e3)
    loads = np.array([[1e3, 160e3, 159e3, 0.0]])
    verdict, criteria, messages = assess_batch(loads, np.zeros(1), np.zeros(1), nominal, limits)[0]
    assert verdict.value == "DANGER"
    assert criteria[0] == "lift_off" and messages[0].startswith("RR wheel lifted off")
