"""Two browser tabs on one ffinit-viz server see the same state and neither breaks the other.

The panel (the app's VizPanel on a rendered 2 s sequence, noise-free model, no overview) runs
in this process; one headless chromium (Debian's, driven by playwright) opens the page in two
tabs. The panel's controls are shared by every client (viser's server GUI), so: a slider
moved in tab A shows the new window's attempt in tab B too; Run pressed in tab B gives a new
attempt number in both; tab A closed, tab B still drives the panel. Waits are on the page's
own signal (the status element's ``data-attempt``), with generous limits.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]
LIMIT_MS = 120_000


def _attempt(page) -> int:
    return int(page.locator("#ffinit-status").get_attribute("data-attempt"))


def _wait_attempt_above(page, n: int) -> None:
    page.wait_for_function(
        f"Number(document.querySelector('#ffinit-status')?.dataset.attempt) > {n}",
        timeout=LIMIT_MS,
    )


def _wait_window(page, w: int) -> None:
    page.wait_for_function(
        f"document.querySelector('#ffinit-status')?.innerText.includes('window {w}')",
        timeout=LIMIT_MS,
    )


@pytest.mark.browser
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian chromium")
def test_two_tabs_share_the_state_and_survive_each_other(sim_dir):
    import viser
    from playwright.sync_api import sync_playwright

    from app.viser_panel import VizPanel
    from ffinit_core.io.asl import read_sequence
    from ffinit_core.session import InitializerSession

    seq = read_sequence(sim_dir(duration_s=2.0))
    session = InitializerSession(seq, base={"model": "perfect"})
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    panel = VizPanel(server, session, overview=False)
    url = f"http://127.0.0.1:{server.get_port()}/"
    try:
        assert panel.worker.wait_idle(120)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            try:
                a = browser.new_page(viewport={"width": 1600, "height": 1000})
                b = browser.new_page(viewport={"width": 1600, "height": 1000})
                for page in (a, b):
                    page.set_default_timeout(LIMIT_MS)  # goto, focus, click too (loaded CI)
                    page.goto(url)
                    page.wait_for_selector("#ffinit-status[data-attempt]", timeout=LIMIT_MS)
                assert _attempt(a) == _attempt(b) == panel.history.count - 1
                # A moves the slider three windows: both tabs show window 3's attempt
                a.bring_to_front()
                slider = a.get_by_role("slider").first
                slider.focus()
                for _ in range(3):
                    a.keyboard.press("ArrowRight")
                for page in (a, b):
                    _wait_window(page, 3)
                assert int(panel.h_window.value) == 3
                assert panel.worker.wait_idle(120)
                n = _attempt(b)
                assert _attempt(a) == n == panel.history.count - 1
                # B presses Run: a new attempt, seen in both tabs
                b.bring_to_front()
                b.get_by_role("button", name="Run", exact=True).click()
                for page in (a, b):
                    _wait_attempt_above(page, n)
                assert panel.worker.wait_idle(120)
                assert _attempt(a) == _attempt(b) == panel.history.count - 1
                # A goes away; B still drives the panel
                a.close()
                n = _attempt(b)
                slider = b.get_by_role("slider").first
                slider.focus()
                b.keyboard.press("ArrowLeft")
                _wait_window(b, 2)
                _wait_attempt_above(b, n)
                assert int(panel.h_window.value) == 2
            finally:
                browser.close()
    finally:
        panel.close()
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
