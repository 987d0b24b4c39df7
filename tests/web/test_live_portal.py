"""The live page's portal view in headless Chromium, fed by the real service: the light portal
in a storm across the rails turns its windward corners from green to red (lifted off)."""

from __future__ import annotations

import subprocess

from tests.service_process import LIGHT_PORTAL, emulating, light_storm_across, running_service
from tests.web.chromium import needs_browser, wait_for

pytestmark = needs_browser

GREEN, RED = "#2e8b57", "#c0392b"  # the page's CORNER_FILL for ok and lifted
# the light portal parked on its brakes, empty beam; its windward corners lift near 25 m/s
STORM = light_storm_across(duration=40.0, peak=32.0, output_rate=20.0)


def corners(browser) -> dict[str, list[str]]:
    """Each corner's state and fill, read in one script (the view is redrawn continually)."""
    return browser.execute_script(
        "return Object.fromEntries(['A1','A2','B1','B2'].map(c => {"
        " const d = document.getElementById('portal-' + c);"
        " return [c, [d.dataset.state, d.getAttribute('fill')]]; }))"
    )


def test_the_portal_view_turns_red_when_the_light_portal_tips(browser, tmp_path):
    scenario = tmp_path / "storm.toml"
    scenario.write_text(STORM)
    light = str(LIGHT_PORTAL)
    # the advisor would first build the light crane's advice table (no shipped one)
    with running_service(tmp_path, "--crane", light, "--no-advice", stdout=subprocess.DEVNULL) as (
        svc
    ):
        browser.get(svc.base + "/")
        assert browser.find_element("id", "portal").get_attribute("data-state") == "none"
        storm = (str(scenario), "--crane", light, "--crane-id", "9", "--speed", "4")
        with emulating(svc.udp, *storm):
            _watch_the_storm(browser)


def _watch_the_storm(browser) -> None:
    """The light portal's storm on the page: calm green corners, then A1 and A2 red."""
    # the emulator simulates the storm before it sends: allow for a loaded machine
    wait_for(lambda: browser.find_elements("id", "card-9"), 180, "the crane's card")
    # calm first: every corner green, the margin shown
    calm = wait_for(
        lambda: (lambda c: c if all(s == ["ok", GREEN] for s in c.values()) else None)(
            corners(browser)
        ),
        30,
        "four green corners",
    )
    assert set(calm) == {"A1", "A2", "B1", "B2"}
    assert browser.find_element("id", "portal-crane").text == "9"
    assert "stability margin" in browser.find_element("id", "portal-margin").text
    # the storm: the windward rail A's corners lift off and turn red; the card says why
    stormy = wait_for(
        lambda: (lambda c: c if c["A1"] == ["lifted", RED] else None)(corners(browser)),
        60,
        "corner A1 red, lifted off",
    )
    assert stormy["A2"][1] == RED and stormy["B1"][0] != "lifted"
    assert "LIFTED" in browser.find_element("id", "portal-A1-text").text
    # a corner counts lifted below 5% of its static load, a little before the margin is 1
    wait_for(
        lambda: browser.execute_script(
            "const s = document.querySelector('#portal-margin span');"
            "return s && s.dataset.level === 'DANGER'"
        ),
        30,
        "the stability margin red",
    )
    card = browser.find_element("id", "card-9")
    wait_for(lambda: card.get_attribute("data-verdict") == "DANGER", 10, "DANGER")
    assert "corner_lift_off" in card.text
