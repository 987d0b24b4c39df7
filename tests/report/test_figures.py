"""The run figure: five panels on one time axis, each with its data, bands and limits."""

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.figure import Figure

from cranesense.report import PANEL_WHEELS, run_figure, save_run_figure
from cranesense.spec import WHEELS, load_crane

N0 = 80_000.0


@pytest.fixture(scope="module")
def limits():
    return load_crane().safety


def _channels(n: int = 401, wind: bool = True) -> dict[str, np.ndarray]:
    t = np.linspace(0.0, 8.0, n)
    out = {"time": t}
    for k, w in enumerate(WHEELS):
        out[f"wheel_load_{w}"] = N0 * (1.0 + 0.25 * np.sin(t + k))
    out["lateral_offset"] = 0.004 * np.sin(2 * t)
    out["vertical_lift"] = 1e-4 * np.abs(np.sin(3 * t))
    if wind:
        out["wind_speed"] = 9.0 + 18.0 * np.clip(t / 3.0, 0.0, 1.0)
    return out


def _panels(fig: Figure) -> dict[str, object]:
    return {ax.get_label(): ax for ax in fig.axes if ax.get_label()}


def test_five_panels_share_time_and_each_has_data(limits):
    ch = _channels()
    fig = run_figure(ch, dict.fromkeys(WHEELS, N0), limits, "synthetic")
    panels = _panels(fig)
    expected = [f"wheel_load_{w}" for w in PANEL_WHEELS] + ["offsets"]
    assert list(panels) == expected
    first = panels[expected[0]]
    for name in expected:
        ax = panels[name]
        assert ax.get_shared_x_axes().joined(first, ax)
        data = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == len(ch["time"])]
        assert data, f"panel {name} has no data line"
        assert all(np.isfinite(np.asarray(ln.get_ydata(), float)).all() for ln in data)
    # the wheel load is drawn in kN
    rr = next(ln for ln in panels["wheel_load_RR"].get_lines() if len(ln.get_xdata()) > 2)
    np.testing.assert_allclose(rr.get_ydata(), ch["wheel_load_RR"] / 1e3)
    assert fig.get_suptitle() == "synthetic"


def test_wheel_panels_have_nominal_line_bands_and_wind(limits):
    fig = run_figure(_channels(), dict.fromkeys(WHEELS, N0), limits, "t")
    panels = _panels(fig)
    for w in PANEL_WHEELS:
        ax = panels[f"wheel_load_{w}"]
        assert w in ax.get_title(loc="left")
        levels = {
            round(float(ln.get_ydata()[0]), 6) for ln in ax.get_lines() if len(ln.get_ydata()) == 2
        }
        assert {80.0, 64.0, 96.0} <= levels  # nominal and the ±20% alarm lines [kN]
        assert len(ax.patches) == 3  # ±10% band and the two 10-20% bands
        twins = [o for o in fig.axes if o is not ax and o.bbox.bounds == ax.bbox.bounds and o.lines]
        assert any("wind" in o.get_ylabel() for o in twins)
    off = panels["offsets"]
    limit_levels = {round(float(ln.get_ydata()[0]), 6) for ln in off.get_lines()[1:]}
    assert limit_levels == {-10.0, 10.0}  # lateral limit [mm]


def test_no_wind_channel_still_draws_five_panels(limits):
    fig = run_figure(_channels(wind=False), dict.fromkeys(WHEELS, N0), limits, "no wind")
    assert len(_panels(fig)) == 5
    assert not any("wind" in ax.get_ylabel() for ax in fig.axes)


def test_missing_channel_is_named(limits):
    ch = _channels()
    del ch["vertical_lift"]
    with pytest.raises(KeyError, match="vertical_lift"):
        run_figure(ch, dict.fromkeys(WHEELS, N0), limits, "x")


def test_save_writes_a_png(tmp_path, limits):
    path = save_run_figure(
        tmp_path / "run.png", _channels(), dict.fromkeys(WHEELS, N0), limits, "saved"
    )
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = mpimg.imread(path)
    assert image.shape[1] == 1100  # 10 in at 110 dpi
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.png"]
