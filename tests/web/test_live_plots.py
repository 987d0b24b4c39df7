"""The live page against a fake event stream: uPlot legends, advice, portal view, replay, token.

The page is served by :func:`cranesense.web.live.mount` itself, in a thread of this process, with
a snapshot callable the test steers instead of a running service (no UDP, no model).
"""

from __future__ import annotations

import asyncio
import math
import socket
import threading
import time

import pytest
from aiohttp import web

from cranesense.interfaces.http_auth import load_tokens, protect
from cranesense.web import live
from tests.service_process import free_port
from tests.web.chromium import needs_browser, wait_for

pytestmark = needs_browser

WHEELS = ("FL", "FR", "RL", "RR")
CORNERS = ("A1", "A2", "B1", "B2")
N0 = 180_000.0  # nominal wheel load [N]
C0 = 500_000.0  # static corner load [N]
LIMITS = {
    "wheel_load_warning": 0.1,
    "wheel_load_alarm": 0.2,
    "lateral_offset_limit": 0.01,
    "vertical_lift_tolerance": 0.0005,
    "brake_margin_warning": 1.2,
    "corner_load_warning": 0.1,
    "corner_load_alarm": 0.25,
}
ADVICE = {
    "max_trolley_torque": 12_000.0,
    "max_gantry_torque": 30_000.0,
    "max_speed": 0.4,
    "stop_recommended": True,
    "reasons": ["gust above the alarm limit"],
    "wind_alarm": "alarm",
}
TOKEN = "tok-" + "x" * 28


def portal(change: dict[str, float], lifted=(), margin=1.6, trolley_x=4.0) -> dict:
    return {
        "corner_loads": {c: C0 * (1 + change.get(c, 0.0)) for c in CORNERS},
        "corner_load_change": {c: change.get(c, 0.0) for c in CORNERS},
        "lifted": list(lifted),
        "stability_margin": margin,
        "trolley_x": trolley_x,
    }


class FakeStore:
    """The two reads the history route makes: ten seconds of samples and verdicts before now."""

    def __init__(self) -> None:
        now = time.time()
        self.times = [now - 10 + 0.1 * k for k in range(100)]

    def samples(self, crane, start, end, station=None):
        return [
            {"sensor_time": t, "received_time": t, "wind_speed": 20.0, "theta": 0.01}
            for t in self.times
        ]

    def verdicts(self, crane, start, end, station=None):
        rows = []
        for t in self.times:
            row = {"time": t, "verdict": "WARNING", "lateral_offset": 0.002}
            row |= {f"wheel_load_{w}": N0 * 1.05 for w in WHEELS}
            row |= {f"nominal_wheel_load_{w}": N0 for w in WHEELS}
            row |= {f"gantry_load_{c}": C0 for c in CORNERS}
            rows.append(row)
        return rows


class FakeFeed:
    """``live.mount`` on an aiohttp app in its own thread; each ``snapshot`` is a new point."""

    def __init__(self, tokens=None) -> None:
        self.t0 = time.monotonic()
        self.portal: dict | None = None
        self.advice: dict | None = ADVICE
        self.port = free_port(socket.SOCK_STREAM)
        self.base = f"http://127.0.0.1:{self.port}"
        self.loop = asyncio.new_event_loop()
        app = web.Application()
        if tokens is not None:
            protect(app, tokens)
        live.mount(app, self.snapshot, FakeStore(), rate=10.0)
        self.runner = web.AppRunner(app)
        self.loop.run_until_complete(self.runner.setup())
        site = web.TCPSite(self.runner, "127.0.0.1", self.port)
        self.loop.run_until_complete(site.start())
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def snapshot(self) -> dict:
        t = time.monotonic() - self.t0
        wobble = 0.05 * math.sin(t)
        card = {
            "crane_id": 3,
            "verdict": "WARNING",
            "criteria": ["wind"],
            "reasons": ["gust 21 m/s"],
            "indicators": {
                **{f"wheel_load_{w}": N0 * (1 + wobble * (-1) ** k) for k, w in enumerate(WHEELS)},
                "lateral_offset": 0.002 * math.sin(t),
                "vertical_lift": 0.0,
            },
            "nominal_wheel_load": dict.fromkeys(WHEELS, N0),
            "model_version": 1,
            "data_age": 0.05,
            "sensor_time": 1000.0 + t,
            "advice": self.advice,
            "measured": {"wind_speed": 18 + 2 * math.sin(t), "theta": 0.01 * math.sin(t)},
        }
        if self.portal is not None:
            card["portal"] = self.portal
        return {"time": time.time(), "limits": LIMITS, "cranes": [card]}

    def close(self) -> None:
        asyncio.run_coroutine_threadsafe(self.runner.cleanup(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)
        self.loop.close()


@pytest.fixture
def feed():
    f = FakeFeed()
    try:
        yield f
    finally:
        f.close()


def legend(browser, plot: str) -> list[str]:
    return browser.execute_script(
        f"return [...document.querySelectorAll('#{plot} .u-legend .u-series .u-label')]"
        ".map(e => e.textContent)"
    )


def points(browser, plot: str) -> int:
    return browser.execute_script(
        f"return Number(document.getElementById('{plot}').dataset.points || 0)"
    )


def test_plots_name_every_wheel_and_limit_and_the_card_shows_advice(browser, feed):
    feed.portal = portal({})
    browser.get(feed.base + "/")
    wait_for(lambda: browser.find_elements("id", "card-3"), 20, "the crane's card")
    plots = ("plot-wind", "plot-loads", "plot-offsets", "plot-swing", "plot-corners")
    wait_for(lambda: all(points(browser, p) > 5 for p in plots), 20, "points on every plot")
    assert browser.execute_script("return typeof uPlot") == "function"
    loads = legend(browser, "plot-loads")
    assert set(WHEELS) <= set(loads), loads
    assert {"warning +10%", "warning -10%", "alarm +20%", "alarm -20%"} <= set(loads), loads
    offsets = legend(browser, "plot-offsets")
    assert {"lateral offset", "vertical lift", "lateral limit +10.0 mm"} <= set(offsets)
    assert "lift tolerance 0.50 mm" in offsets
    assert set(CORNERS) <= set(legend(browser, "plot-corners"))
    # with the cursor elsewhere the legend gives the latest value of each line
    fl = browser.execute_script(
        "return document.querySelectorAll('#plot-loads .u-legend .u-series .u-value')[1]"
        ".textContent"
    )
    assert 170 < float(fl) < 190, fl
    # the lines are drawn: uPlot paints a canvas per plot
    assert browser.execute_script(
        "return ['plot-wind','plot-loads','plot-offsets','plot-swing','plot-corners']"
        ".every(id => document.querySelector('#' + id + ' canvas').width > 100)"
    )
    # another window width (one column instead of three): the plots follow their boxes
    width = (
        "const b = document.getElementById('plot-wind');"
        "return [b.querySelector('.uplot').offsetWidth, b.clientWidth]"
    )
    before, _ = browser.execute_script(width)
    browser.set_window_size(800, 1000)
    wait_for(
        lambda: (lambda w: w[0] != before and abs(w[0] - w[1]) <= 2)(browser.execute_script(width)),
        10,
        "the plots to take their boxes' new width",
    )
    advice, stop = browser.execute_script(
        "const c = document.getElementById('card-3');"
        "return [c.querySelector('.advice').textContent, c.querySelector('.stop').textContent]"
    )
    advice = " ".join(advice.split())
    assert "max torque trolley 12.0 kN*m, gantry 30.0 kN*m" in advice, advice
    assert "max speed 0.40 m/s" in advice and "wind alarm alarm" in advice, advice
    assert stop == "STOP recommended: gust above the alarm limit"
    # nothing but the page itself and its event stream was asked for
    urls = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name)"
    )
    assert all(u.startswith(feed.base) for u in urls), urls
    feed.advice = {**ADVICE, "stop_recommended": False, "reasons": []}
    wait_for(
        lambda: browser.execute_script(
            "return !document.querySelector('#card-3 .stop')"
            " && document.querySelector('#card-3 .advice').dataset.stop === 'no'"
        ),
        10,
        "the stop advice to go",
    )


def corner_states(browser) -> dict[str, list[str]]:
    return browser.execute_script(
        "return Object.fromEntries(['A1','A2','B1','B2'].map(c => {"
        " const e = document.getElementById('portal-' + c);"
        " return [c, [e.dataset.state, e.getAttribute('fill'),"
        "  document.getElementById('portal-' + c + '-text').textContent]]; }))"
    )


def test_portal_view_turns_a_corner_red(browser, feed):
    browser.get(feed.base + "/")
    wait_for(lambda: browser.find_elements("id", "card-3"), 20, "the crane's card")
    note = wait_for(
        lambda: browser.find_element("id", "portal-note").text, 10, "the portal view's note"
    )
    assert note == "no portal data"
    assert {s for s, _, _ in corner_states(browser).values()} == {"none"}
    assert browser.find_element("id", "corners-panel").get_attribute("style") == "display: none;"

    feed.portal = portal({"A1": 0.04, "B2": -0.03})
    wait_for(lambda: {s for s, _, _ in corner_states(browser).values()} == {"ok"}, 10, "all green")
    st = corner_states(browser)
    assert st["A1"][1] == "#2e8b57" and st["A1"][2] == "520 kN +4%", st
    trolley = browser.find_element("id", "portal-trolley")
    assert trolley.get_attribute("visibility") == "visible"
    assert float(trolley.get_attribute("x")) > 150  # +4 m: towards rail B
    assert "trolley x = +4.00 m" in browser.find_element("id", "portal").text
    assert "stability margin 1.60" in browser.find_element("id", "portal-margin").text

    feed.portal = portal({"A2": -0.12, "B1": 0.4, "B2": -0.3}, lifted=["A1"], margin=0.95)
    wait_for(lambda: corner_states(browser)["A1"][0] == "lifted", 10, "A1 lifted off")
    st = corner_states(browser)
    assert st["A1"] == ["lifted", "#c0392b", "LIFTED"], st
    assert st["B1"][:2] == ["alarm", "#c0392b"] and st["B2"][:2] == ["alarm", "#c0392b"], st
    assert st["A2"][:2] == ["warning", "#e0a100"], st
    level = browser.execute_script(
        "return document.querySelector('#portal-margin [data-level]').dataset.level"
    )
    assert level == "DANGER"

    feed.portal = {**portal({}), "trolley_x": None, "stability_margin": None}
    wait_for(
        lambda: (
            browser.find_element("id", "portal-trolley").get_attribute("visibility") == "hidden"
        ),
        10,
        "the trolley hidden",
    )
    assert "trolley position not known" in browser.find_element("id", "portal").text


def test_token_form_then_replay_on_the_new_plots(browser, tmp_path):
    tokens = tmp_path / "tokens.txt"
    tokens.write_text(TOKEN + "\n")
    feed = FakeFeed(load_tokens(tokens))
    try:
        browser.get(feed.base + "/")
        wait_for(lambda: browser.find_element("id", "login").is_displayed(), 10, "the token form")
        assert browser.find_element("id", "status").text == "token needed"
        browser.find_element("id", "token").send_keys(TOKEN)
        browser.find_element("id", "token-go").click()
        wait_for(lambda: browser.find_elements("id", "card-3"), 20, "the crane's card")
        assert not browser.find_element("id", "login").is_displayed()
        browser.find_element("id", "replay-go").click()
        wait_for(
            lambda: browser.find_element("id", "replay-state").text == "replay done",
            20,
            "the replay to end",
        )
        n, corners = browser.execute_script(
            "const s = window.cranesense;"
            "return [s.replay.length, s.plots.corners ? s.plots.corners.data[1].length : 0]"
        )
        assert n == 100 and corners > 50, (n, corners)
        assert points(browser, "plot-loads") > 50
        # the bands come from the stored nominal loads: +20% of 180 kN
        alarm = browser.execute_script("return window.cranesense.plots.loads.data[5].at(-1)")
        assert alarm == pytest.approx(216.0)
        browser.find_element("id", "replay-live").click()
        assert browser.execute_script("return window.cranesense.replay") is None
    finally:
        feed.close()
