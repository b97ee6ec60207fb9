"""A real browser on ffinit-viz: Debian chromium driven by pip playwright (never downloaded).

Starts ``ffinit-viz`` as a user would (a subprocess printing one URL), loads the page, moves
the window slider, presses Run, sees the status text change, finds the embedded Rerun
viewer frame loaded and drawing, and saves a screenshot to test-artifacts/ui.png.

Robust on a loaded machine (issue 18): every wait is on the page's own readiness signals
(the status element's ``data-attempt`` / ``data-running``, the Rerun frame's load event and
the attempt number its viewer draws, app/viewer_marker.py), with generous limits
(``WAIT_S``), never a fixed sleep.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from app.net import free_ports
from app.recording import column, read_rrd

ROOT = Path(__file__).resolve().parents[1]
#: Limit of every wait on a readiness signal: a loaded 2-core machine runs an attempt (or
#: starts the app, or compiles the Rerun viewer) many times slower than an idle one.
WAIT_S = 240.0
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def wait_viewer_attempt(frame_el, ok, timeout_s: float = WAIT_S) -> int | None:
    """Poll screenshots of the Rerun frame until the attempt its viewer draws (the marker of
    app/viewer_marker.py, None before it draws one) satisfies ``ok``; returns it. Each poll
    waits for the viewer to render a frame (a screenshot), so no sleep is needed."""
    import io

    import numpy as np
    from PIL import Image

    from app.viewer_marker import read_marker

    deadline = time.monotonic() + timeout_s
    seen = None
    while time.monotonic() < deadline:
        png = frame_el.screenshot(animations="allow", caret="initial")
        seen = read_marker(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")))
        if ok(seen):
            return seen
    raise AssertionError(f"the Rerun viewer drew attempt {seen} after {timeout_s:.0f} s")


@pytest.fixture
def viz_url(sim_dir, tmp_path):
    seq_dir = sim_dir(duration_s=2.0)
    port, grpc, web = free_ports(3)
    record = tmp_path / "session.rrd"
    cmd = [
        sys.executable,
        "-m",
        "app.cli_viz",
        "--seq",
        str(seq_dir),
        "--model",
        "perfect",
        "--port",
        str(port),
        "--rerun-port",
        str(grpc),
        "--rerun-web-port",
        str(web),
        "--no-overview",
        "--record",
        str(record),
        "--viewer-marker",
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    deadline = time.monotonic() + WAIT_S
    while not lines and time.monotonic() < deadline and proc.poll() is None:
        reader.join(timeout=0.1)

    def stop() -> int:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # the app saves --record, stops its Rerun server
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    try:
        assert lines, f"ffinit-viz printed no URL: {proc.stderr.read() if proc.poll() else ''}"
        yield lines[0].strip(), lines, port, web, record, stop
    finally:
        stop()


@pytest.mark.browser
def test_page_slider_run_status_and_rerun_frame(viz_url):
    from playwright.sync_api import sync_playwright

    url, lines, port, web, record, stop = viz_url
    assert url == f"http://127.0.0.1:{port}/"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.set_default_timeout(WAIT_S * 1e3)
            page.goto(url)
            status = page.locator("#ffinit-status")
            page.wait_for_selector('#ffinit-status[data-attempt="0"]')
            first = status.inner_text()
            assert "window 0" in first and ("SUCCESS" in first or "FAILED" in first)
            assert "Synthetic data, emulated model" in page.content()
            # move the window slider three steps: auto-run posts the new window
            slider = page.get_by_role("slider").first
            slider.focus()
            for _ in range(3):
                slider.press("ArrowRight")
            page.wait_for_function(
                "document.querySelector('#ffinit-status')?.innerText.includes('window 3')"
            )
            after_slider = status.inner_text()
            assert after_slider != first
            attempt = int(status.get_attribute("data-attempt"))
            # Run re-runs the same window: a new attempt number
            page.get_by_role("button", name="Run", exact=True).click()
            page.wait_for_function(
                f"Number(document.querySelector('#ffinit-status')?.dataset.attempt) > {attempt}"
            )
            assert "window 3" in status.inner_text()
            # the embedded Rerun web viewer, served on 127.0.0.1, has loaded its page
            frame_el = page.wait_for_selector("iframe#ffinit-rerun")
            assert frame_el.get_attribute("src").startswith(f"http://127.0.0.1:{web}/")
            frame = frame_el.content_frame()
            frame.wait_for_load_state("load")
            frame.wait_for_selector("canvas")
            assert frame.title() == "Rerun Viewer"
            # the viewer has drawn the recording: the attempt number it shows (its marker)
            newest = int(status.get_attribute("data-attempt"))
            drawn = wait_viewer_attempt(frame_el, lambda a: a is not None and a <= newest)
            assert 0 <= drawn <= newest
            out = ROOT / "test-artifacts" / "ui.png"
            out.parent.mkdir(exist_ok=True)
            page.screenshot(path=str(out))
            assert out.stat().st_size > 10_000
        finally:
            browser.close()
    assert stop() == 0  # Ctrl-C: a clean exit that saves --record
    assert len(lines) == 1  # the app printed one URL and nothing else on stdout
    ent = read_rrd(record)
    params = [json.loads(p[0]) for p in column(ent["diagnostics/params"], "params_json")]
    assert params[0]["window_index"] == 0 and params[-1]["window_index"] == 3
    assert len(params) >= 3  # the first attempt, the slider's last, Run
    assert len(column(ent["diagnostics/failure"], "TextLog:text")) == len(params)


# ---------------------------------------------------------------------------- issue 15
ARTIFACTS = ROOT / "test-artifacts"
STATUS = "#ffinit-status"


def _control(page, label: str):
    """The typed input of the viser control labelled ``label`` (a slider's number field, not
    its hidden or range inputs). The label is matched on its whole text: viser breaks long
    labels into several text nodes ("K (points /", "", " frame)")."""
    return page.locator(
        f"xpath=//*[normalize-space(.)='{label}' and not(.//*[normalize-space(.)='{label}'])]"
        "/ancestor::*[.//input][1]"
        "//input[not(@type='hidden') and not(@type='range')]"
    ).first


def _set_number(page, label: str, value) -> None:
    box = _control(page, label)
    box.fill(str(value))
    box.press("Enter")


def _choose(page, label: str, option: str) -> None:
    _control(page, label).click()
    page.get_by_role("option", name=option, exact=True).click()


def _wait_status(page, condition: str, timeout_s: float = WAIT_S) -> None:
    """Wait on the page's own readiness signal: the status element's data attributes."""
    find = f"const s = document.querySelector('{STATUS}')"
    js = f"(() => {{ {find}; return !!s && ({condition}); }})()"
    page.wait_for_function(js, timeout=timeout_s * 1e3)


def _attempt(page) -> int:
    return int(page.get_attribute(STATUS, "data-attempt"))


def _change(page, action, condition: str = "true", timeout_s: float = WAIT_S) -> None:
    """Do ``action`` and wait for a newer finished attempt that satisfies ``condition``."""
    k = _attempt(page)
    action()
    newer = f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'"
    _wait_status(page, f"{newer} && ({condition})", timeout_s)


def _shot(page, name: str, selector: str | None = None) -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    out = ARTIFACTS / name
    if selector is not None:
        page.locator(selector).first.scroll_into_view_if_needed()
    page.screenshot(path=str(out))
    assert out.stat().st_size > 10_000
    return out


@pytest.fixture
def viz_issue15(sim_dir, tmp_path):
    """ffinit-viz on a 2 s rendered sequence with the perfect model, overview on, the panel
    page only (the Rerun viewer's own page is not loaded: the panel is what is tested)."""
    seq_dir = sim_dir(duration_s=2.0)
    port, grpc, web = free_ports(3)
    cmd = [
        sys.executable, "-m", "app.cli_viz", "--seq", str(seq_dir), "--model", "perfect",
        "--port", str(port), "--rerun-port", str(grpc), "--rerun-web-port", str(web),
        "--start-window", "10",
    ]  # fmt: skip
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    url = proc.stdout.readline().strip()
    try:
        assert url.startswith("http://127.0.0.1:"), proc.stderr.read() if proc.poll() else url
        yield url, web
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.mark.browser
def test_checks_evidence_cancel_and_overview_in_chromium(viz_issue15):
    """The issue's walk in a real browser: a success with its margins, a window refused by
    the rotation gate with its checks (the failing one marked, the rest not reached) and
    its gyro evidence, each failure category's evidence, the status pinned while the panel
    scrolls, Cancel during a deliberately slow attempt, the overview after a method switch.
    Screenshots: test-artifacts/ (described in docs/app.md)."""
    from playwright.sync_api import sync_playwright

    url, web = viz_issue15
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
            ctx.route(f"http://127.0.0.1:{web}/**", lambda route: route.abort())
            page = ctx.new_page()
            page.set_default_timeout(WAIT_S * 1e3)
            page.goto(url)
            _wait_status(page, "s.dataset.attempt === '0' && s.dataset.running === '0'")
            # --- a success with every check and its margin
            assert page.get_attribute(STATUS, "data-outcome") == "success"
            rows = page.locator("#ffinit-checks tr[data-check]")
            statuses = rows.evaluate_all("rs => rs.map(r => r.dataset.status)")
            assert len(statuses) >= 15 and set(statuses) == {"pass"}
            names = rows.evaluate_all("rs => rs.map(r => r.dataset.check)")
            assert names[:4] == [
                "obs.window_outside", "obs.too_few_frames", "obs.imu_gap", "obs.low_rotation"
            ]  # fmt: skip
            margin = page.locator('#ffinit-checks tr[data-check="nl.residual"] td').nth(3)
            assert "px" in margin.inner_text() and "%" in margin.inner_text()
            assert page.locator("#ffinit-legend").inner_text().count("\n") >= 4
            _shot(page, "success_margins.png", "#ffinit-checks")
            # --- obs: the rotation gate raised above any window's rotation
            _change(
                page,
                lambda: _set_number(page, "min rotation [deg]", 300),
                "s.dataset.reason === 'obs.low_rotation'",
            )
            failed = page.locator('#ffinit-checks tr[data-status="fail"]')
            assert failed.count() == 1 and failed.get_attribute("data-check") == "obs.low_rotation"
            after = page.locator("#ffinit-checks tr[data-check]").evaluate_all(
                "rs => rs.map(r => r.dataset.status)"
            )
            k = after.index("fail")
            assert set(after[:k]) == {"pass"} and set(after[k + 1 :]) == {"not reached"}
            obs = page.locator('#ffinit-evidence details[data-category="obs"]')
            assert obs.get_attribute("open") is not None
            for plot in ("obs/rotation", "obs/gyro", "obs/accel"):
                assert obs.locator(f'svg[data-plot="{plot}"]').count() == 1
            assert "gate 300" in obs.locator('svg[data-plot="obs/rotation"]').inner_html()
            _shot(page, "evidence_obs.png", '#ffinit-evidence svg[data-plot="obs/gyro"]')
            # the status stays pinned at the top while the panel is scrolled to the evidence
            top = page.locator(STATUS).bounding_box()["y"]
            assert top < 250, top
            assert page.locator(STATUS).is_visible()
            # --- lin: two keyframes give rank 4 (paper supp.)
            success = "s.dataset.outcome === 'success'"
            _change(page, lambda: _set_number(page, "min rotation [deg]", 10), success)
            _change(
                page,
                lambda: _set_number(page, "keyframes", 2),
                "s.dataset.reason === 'lin.rank_deficient'",
            )
            lin = page.locator('#ffinit-evidence details[data-category="lin"]')
            assert lin.get_attribute("open") is not None
            assert lin.locator('svg[data-plot="lin/singular_values"]').count() == 1
            _shot(page, "evidence_lin.png", '#ffinit-evidence svg[data-plot="lin/singular_values"]')
            # --- nl: a residual threshold below what the refinement reaches
            _change(page, lambda: _set_number(page, "keyframes", 5), success)
            _change(
                page,
                lambda: _set_number(page, "max residual [px]", 0.001),
                "s.dataset.reason === 'nl.residual'",
            )
            nl = page.locator('#ffinit-evidence details[data-category="nl"]')
            for plot in ("nl/residual_frames", "nl/residual_regions", "nl/cost"):
                assert nl.locator(f'svg[data-plot="{plot}"]').count() == 1
            assert page.locator("#ffinit-scales td").count() == 9
            _shot(page, "evidence_nl.png", '#ffinit-evidence svg[data-plot="nl/residual_frames"]')
            # --- cov: no option makes it fail; its evidence on a success
            _change(page, lambda: _set_number(page, "max residual [px]", 0.55), success)
            cov = page.locator('#ffinit-evidence details[data-category="cov"]')
            cov.locator("summary").click()
            assert cov.locator('svg[data-plot="cov/eigenvalues"]').count() == 1
            _shot(page, "evidence_cov.png", '#ffinit-evidence svg[data-plot="cov/eigenvalues"]')
            # --- Cancel during a deliberately slow attempt
            page.locator("text=auto-run").first.click()  # off: set everything, then Run
            _choose(page, "model profile", "vggt")
            for label, value in (("K (points / frame)", 2000), ("iterations", 5000),
                                 ("threshold", 0.001)):  # fmt: skip
                _set_number(page, label, value)
            k = _attempt(page)
            page.get_by_role("button", name="Run", exact=True).click()
            in_ransac = "document.querySelector('#ffinit-running').innerText.includes('ransac')"
            _wait_status(page, f"s.dataset.running === '1' && {in_ransac}")
            t0 = time.monotonic()
            page.get_by_role("button", name="Cancel", exact=True).click()
            _wait_status(page, f"Number(s.dataset.attempt) > {k} && s.dataset.running === '0'")
            returned = time.monotonic() - t0
            assert page.get_attribute(STATUS, "data-outcome") == "cancelled"
            assert "cancelled by the user during ransac" in page.locator(STATUS).inner_text()
            # the issue's 2 s holds on a quiet machine (measured under 2 s); the bound here only
            # has to tell a cancelled attempt (status back in seconds) from one left running
            # (minutes at K = 2000, 5000 hypotheses): 2.8 s were measured with the suite running
            print(f"Cancel: status back after {returned:.2f} s")
            assert returned < 10.0, returned
            _shot(page, "cancelled.png")
            # --- the overview completes after a method switch
            _choose(page, "model profile", "perfect")
            for label, value in (("K (points / frame)", 100), ("iterations", 200),
                                 ("threshold", 0.03)):  # fmt: skip
                _set_number(page, label, value)
            _choose(page, "method", "sc")
            page.wait_for_function(
                "(() => { const o = document.querySelector('#ffinit-overview');"
                " return o && o.dataset.windows && o.dataset.done === o.dataset.windows; })()",
                timeout=3 * WAIT_S * 1e3,  # 30 windows of sc
            )
            windows = int(page.get_attribute("#ffinit-overview", "data-windows"))
            # 2 s at 20 Hz: frames at 0, 0.05, ..., 2.0 s (41); the first 10 lack a full window
            assert windows == 31
            page.get_by_role("button", name="next failure →").click()
        finally:
            browser.close()
