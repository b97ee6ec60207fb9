"""Issue 30 in a real browser (Debian chromium, pip playwright): the viewer shows what the
panel shows, why? says what it explains and goes grey on a change, typed numbers are
numbers and the window length keeps the time.

One ffinit-viz (a 2 s rendered sequence, the perfect model, ``--viewer-marker``, no
overview) for the file's tests, run in order. The attempt the embedded Rerun viewer draws
is read from its screenshots (the marker of app/viewer_marker.py, as
benchmarks/bench_viewer_lag.py does); every wait is on a readiness signal of the page,
limited by ``WAIT_S``. Screenshots of the new panel: test-artifacts/panel_*.png.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from test_browser_viz import (
    ARTIFACTS,
    CHROMIUM,
    CHROMIUM_ARGS,
    ROOT,
    STATUS,
    WAIT_S,
    _attempt,
    _control,
    _set_number,
    _wait_status,
    wait_viewer_attempt,
)

from app.net import free_ports
from app.recording import read_rrd

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def app(sim_dir, tmp_path_factory):
    """(page, frame element of the Rerun viewer, stop() -> the saved recording's entities)."""
    from playwright.sync_api import sync_playwright

    seq_dir = sim_dir(duration_s=2.0)
    record = tmp_path_factory.mktemp("rec") / "session.rrd"
    port, grpc, web = free_ports(3)
    cmd = [
        sys.executable, "-m", "app.cli_viz", "--seq", str(seq_dir), "--model", "perfect",
        "--port", str(port), "--rerun-port", str(grpc), "--rerun-web-port", str(web),
        "--no-overview", "--viewer-marker", "--start-window", "10", "--record", str(record),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "XDG_DATA_HOME": str(record.parent)}
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)  # fmt: skip
    url = proc.stdout.readline().strip()

    def stop() -> dict:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # saves --record
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return read_rrd(record)

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            assert url.startswith("http://127.0.0.1:"), proc.stderr.read() if proc.poll() else url
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.set_default_timeout(WAIT_S * 1e3)
            page.goto(url)
            _wait_status(page, "s.dataset.attempt === '0' && s.dataset.running === '0'")
            frame_el = page.wait_for_selector("iframe#ffinit-rerun")
            frame_el.content_frame().wait_for_selector("canvas")
            yield page, frame_el, stop
        finally:
            browser.close()
            stop()


def _why_done(page) -> None:
    page.wait_for_function(
        "(() => { const w = document.querySelector('#ffinit-why');"
        " return w && w.dataset.attempt !== undefined && w.dataset.stale === '0'; })()"
    )


def _why(page) -> int:
    """why? on the attempt shown (unless its block already explains it); returns it."""
    k = _attempt(page)
    why = page.locator("#ffinit-why")
    shown = why.count() and why.get_attribute("data-attempt") == str(k)
    if not shown or why.get_attribute("data-stale") != "0":
        page.get_by_role("button", name="why?", exact=True).click()
        _why_done(page)
    return k


def test_why_never_moves_the_viewers_attempt(app):
    """Item 1: why?'s substituted attempts never move the viewer's attempt cursor (they were
    attempts k+1..k+12 before: the viewer ended on "attempt 42 · why: the true biases" while
    the panel showed 40)."""
    page, frame_el, _ = app
    k = _attempt(page)
    assert wait_viewer_attempt(frame_el, lambda a: a == k) == k
    assert _why(page) == k
    why = page.locator("#ffinit-why")
    assert why.get_attribute("data-attempt") == str(k) and _attempt(page) == k
    assert why.locator("tr").count() - 1 >= 5  # the original and its substitutions ran
    # the viewer still draws attempt k (read twice: it had time to draw the substitutions)
    assert wait_viewer_attempt(frame_el, lambda a: a is not None) == k
    assert wait_viewer_attempt(frame_el, lambda a: a is not None) == k


def test_why_names_its_attempt_and_goes_grey_and_the_viewer_follows_a_scrub(app):
    """Item 3 (and 4), then item 1's scrub: why? titled with its attempt, window and time;
    gravity, velocity and scale with their changes and whether each substitution is a fix;
    the pinned block within a third of the panel's height; greyed at once when the window
    moves; after the scrub the viewer draws the panel's attempt; the compare table on one
    line per method."""
    page, frame_el, _ = app
    k = _why(page)
    window = page.get_attribute(STATUS, "data-window")
    why = page.locator("#ffinit-why")
    assert why.get_attribute("data-window") == window
    text = why.inner_text()
    assert f"why? · attempt {k} · window {window} · t = " in text
    for head in ("gravity (°)", "velocity (m/s)", "scale (%)", "fix"):
        assert head in text, head
    # the pinned block (the innermost Paper holding the status): at most a third of the
    # panel's height (its scroll area), the rest scrolls under it (issue 30: 620 of 780 px)
    pinned = page.locator(".mantine-Paper-root:has(#ffinit-status)").last.bounding_box()
    panel_h = page.locator(".mantine-ScrollArea-viewport:has(#ffinit-status)").first.evaluate(
        "v => v.clientHeight"
    )
    assert pinned["height"] <= panel_h / 3 + 1, (pinned, panel_h)
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "panel_why.png"))
    # a window move greys it at once, saying why; the viewer follows the scrub
    slider = page.get_by_role("slider").first
    slider.focus()
    slider.press("ArrowLeft")
    page.wait_for_function("document.querySelector('#ffinit-why')?.dataset.stale === '1'")
    assert "stale" in why.inner_text()
    for _ in range(3):
        slider.press("ArrowRight")
    want = str(int(window) + 2)
    _wait_status(page, f"s.dataset.window === '{want}' && s.dataset.running === '0'")
    newest = _attempt(page)
    assert wait_viewer_attempt(frame_el, lambda a: a == newest) == newest
    # compare: one line per method (a wrapped cell would make a row two lines high)
    page.locator("text=compare all methods").first.click()
    _wait_status(page, f"Number(s.dataset.attempt) > {newest} && s.dataset.running === '0'")
    rows = page.locator("#ffinit-compare tr[data-method]")
    assert rows.count() >= 2
    heights = rows.evaluate_all("rs => rs.map(r => r.getBoundingClientRect().height)")
    font = page.locator("#ffinit-compare").evaluate("t => parseFloat(getComputedStyle(t).fontSize)")
    assert max(heights) < 2 * 1.2 * font, (heights, font)
    rows.first.scroll_into_view_if_needed()
    page.screenshot(path=str(ARTIFACTS / "panel_compare.png"))
    k = _attempt(page)
    page.locator("text=compare all methods").first.click()
    _wait_status(page, f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'")


def test_typed_numbers_and_the_window_length_keep_the_time(app):
    """Item 5: 1e3 is 1000 and 1.5 is rounded (saying so), junk is a red note that runs
    nothing; a window length the sequence cannot hold and back keeps t (window 10)."""
    page, _, stop = app
    slider = page.get_by_role("slider").first
    at = int(page.get_attribute(STATUS, "data-window"))
    if at != 10:  # back to window 10 (t = 1.00 s)
        slider.focus()
        for _ in range(abs(at - 10)):
            slider.press("ArrowLeft" if at > 10 else "ArrowRight")
        _wait_status(page, "s.dataset.window === '10' && s.dataset.running === '0'")
    t_text = page.locator(STATUS).inner_text().split("t = ")[1].split(" s")[0]
    k = _attempt(page)
    _set_number(page, "K (points / frame)", "1e3")
    _wait_status(page, f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'")
    note = page.locator("#ffinit-input-note")
    assert note.get_attribute("data-kind") == ""
    k = _attempt(page)
    _set_number(page, "K (points / frame)", "1.5")
    _wait_status(page, f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'")
    assert note.get_attribute("data-kind") == "adjusted" and "rounded to 2" in note.inner_text()
    assert _control(page, "K (points / frame)").input_value() == "2"
    k = _attempt(page)
    _set_number(page, "K (points / frame)", "abc")
    page.wait_for_function(
        "document.querySelector('#ffinit-input-note')?.dataset.kind === 'invalid'"
    )
    assert "kept 2" in note.inner_text()
    color = note.evaluate("n => getComputedStyle(n).color")
    assert color == "rgb(183, 28, 28)", color  # red
    time.sleep(2.0)  # nothing may run: the note is the whole answer
    assert _attempt(page) == k
    _set_number(page, "K (points / frame)", "100")
    _wait_status(page, f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'")
    # window length: 100000 (clamped to 10 s, longer than this 2 s sequence), then 0.5 s
    k = _attempt(page)
    _set_number(page, "window length [s]", "100000")
    page.wait_for_function(
        "document.querySelector('#ffinit-input-note')?.innerText.includes('set to 10')"
    )
    _wait_status(page, f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'")
    k = _attempt(page)
    _set_number(page, "window length [s]", "0.5")
    _wait_status(page, f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'")
    assert page.get_attribute(STATUS, "data-window") == "10"
    assert f"t = {t_text} s" in page.locator(STATUS).inner_text()
    page.screenshot(path=str(ARTIFACTS / "panel_numbers.png"))
    # the recording: every attempt at one index (its title, checks and parameters there),
    # the substitutions on their own timeline, K as typed
    ent = stop()
    params = {}
    for b in ent["diagnostics/params"]:
        for row in b.to_pylist():
            values = json.loads(row["params_json"][0])  # AnyValues: a list per row
            if row.get("attempt") is not None:
                params[row["attempt"]] = values
            else:
                assert row.get("why") is not None and "why" in values
    assert any(p["K"] == 1000 for p in params.values())
    for path in ("diagnostics/attempt", "diagnostics/checks"):
        rows = [r for b in ent[path] for r in b.to_pylist()]
        assert {r["attempt"] for r in rows if r.get("attempt") is not None} == set(params), path
