"""The whole-crane envelope figure: a legend naming the criteria that bind and their onsets."""

from __future__ import annotations

import math

import numpy as np

from cranesense.report.whole_envelope_figure import LABELS, whole_envelope_figure


def _texts(fig) -> list[str]:
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def test_legend_names_the_binding_criteria_only():
    theta = np.radians(np.arange(0.0, 360.0, 5.0))
    c, s = np.abs(np.cos(theta)), np.abs(np.sin(theta))
    with np.errstate(divide="ignore"):
        onsets = {
            "trolley_slide": 20.0 / c,  # binds across the rails
            "gantry_slide": 30.0 / s,  # binds along them
            "overturning": np.full(theta.size, 200.0),  # never within the plot
        }
    fig = whole_envelope_figure(theta, onsets, 60.0, "test", markers=[(0.0, 20.0)])
    texts = _texts(fig)
    assert f"binds: {LABELS['trolley_slide']}" in texts
    assert f"binds: {LABELS['gantry_slide']}" in texts
    assert f"binds: {LABELS['overturning']}" not in texts
    assert "onset: overturning" not in texts  # beyond the 60 m/s of the plot
    assert "boundary (first DANGER)" in texts
    assert any("simulated" in t for t in texts)


def test_a_direction_where_nothing_fires_is_left_safe():
    theta = np.radians(np.arange(0.0, 360.0, 90.0))
    onsets = {"overturning": np.array([30.0, math.inf, 30.0, math.inf])}
    fig = whole_envelope_figure(theta, onsets, 40.0, "test")
    assert f"binds: {LABELS['overturning']}" in _texts(fig)
