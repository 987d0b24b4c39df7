"""The live page in headless Chromium: DANGER with lift-off, plots fed, UNKNOWN when stale."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

from tests.service_process import emulating, running_service
from tests.web.chromium import needs_browser, wait_for

pytestmark = needs_browser


def test_storm_gust_shows_danger_then_unknown(browser, tmp_path):
    with (
        running_service(tmp_path, stdout=subprocess.DEVNULL) as (_, udp, base, _),
        emulating(udp, "storm-gust", "--crane-id", "7") as emulator,
    ):
        browser.get(base + "/")
        card = wait_for(lambda: browser.find_elements("id", "card-7"), 60, "the crane's card")[0]
        wait_for(lambda: card.get_attribute("data-verdict") == "DANGER", 30, "DANGER")
        wait_for(lambda: "lifted off" in card.text, 30, "the lift-off reason")
        assert "lift_off" in card.text
        points = browser.execute_script("return window.cranesense.series[7].length")
        assert points > 10
        drawn = browser.execute_script(
            "return ['plot-wind','plot-loads','plot-offsets','plot-swing']"
            ".map(id => Number(document.getElementById(id).dataset.points))"
        )
        assert all(n > 10 for n in drawn), drawn
        shot = tmp_path / "live-page.png"
        browser.save_screenshot(str(shot))
        assert shot.stat().st_size > 20_000
        if os.environ.get("CRANESENSE_SCREENSHOT"):
            shutil.copy(shot, os.environ["CRANESENSE_SCREENSHOT"])
        emulator.terminate()
        emulator.wait(10)
        wait_for(lambda: card.get_attribute("data-verdict") == "UNKNOWN", 5, "UNKNOWN")
        colour = card.value_of_css_property("border-left-color")
        assert colour in (
            "rgba(138, 143, 152, 1)",
            "rgb(138, 143, 152)",
        )  # grey, not the last state


def test_paper_hazard_shows_a_runaway_card(browser, tmp_path):
    with (
        running_service(tmp_path, stdout=subprocess.DEVNULL) as (_, udp, base, _),
        emulating(udp, "paper-hazard", "--crane-id", "8"),
    ):
        browser.get(base + "/")
        wait_for(lambda: browser.find_elements("id", "card-8"), 60, "the crane's card")
        # read the card in one script: it is redrawn ten times a second
        carriage, text, verdict, storm = wait_for(
            lambda: browser.execute_script(
                "const c = document.getElementById('card-8'), r = c.querySelector('.runaway');"
                "return r && [r.dataset.carriage, r.textContent, c.dataset.verdict,"
                " c.querySelector('.storm').textContent]"
            ),
            30,
            "a runaway card",
        )
        assert carriage == "trolley" and verdict == "DANGER"
        assert re.search(r"RUNAWAY: trolley\s+at \+\d\.\d\d m/s", text), text
        assert "brake margin: trolley" in storm and "gust" in storm and "vs limit" in storm


def test_token_form_refuses_a_wrong_token_and_the_right_one_shows_live_data(browser, tmp_path):
    token = "right-token-for-the-page-0123456789"
    (tmp_path / "tokens").write_text(token + "\n")
    tokens = ("--http-tokens", str(tmp_path / "tokens"))
    with (
        running_service(tmp_path, *tokens, token=token, stdout=subprocess.DEVNULL) as svc,
        emulating(svc.udp, "storm-gust", "--crane-id", "9"),
    ):
        base = svc.base
        browser.get(base + "/")
        form = browser.find_element("id", "login")
        wait_for(form.is_displayed, 20, "the token form")
        status = browser.find_element("id", "status")
        assert status.text == "token needed"
        assert not browser.find_elements("id", "card-9")  # no data without a token
        field = browser.find_element("id", "token")
        field.send_keys("a-wrong-token-0123456789")
        browser.find_element("id", "token-go").click()
        state = browser.find_element("id", "login-state")
        wait_for(lambda: state.text == "token refused" and form.is_displayed(), 20, "refusal")
        assert not browser.find_elements("id", "card-9")
        field.clear()
        field.send_keys(token)
        browser.find_element("id", "token-go").click()
        card = wait_for(lambda: browser.find_elements("id", "card-9"), 60, "the crane's card")[0]
        wait_for(lambda: status.text == "live", 10, "live")
        assert not form.is_displayed()
        assert card.get_attribute("data-verdict") in ("SAFE", "WARNING", "DANGER")
        points = wait_for(
            lambda: browser.execute_script("return window.cranesense.series[9].length") > 5,
            30,
            "points in the plots",
        )
        assert points
