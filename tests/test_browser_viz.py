"""A real browser on ffinit-viz: Debian chromium driven by pip playwright (never downloaded).

Starts ``ffinit-viz`` as a user would (a subprocess printing one URL), loads the page, moves
the window slider, presses Run, sees the status text change, finds the embedded Rerun
viewer frame loaded, and saves a screenshot to test-artifacts/ui.png.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from app.recording import column, read_rrd

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def free_ports(n: int) -> list[int]:
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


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
    deadline = time.monotonic() + 60
    while not lines and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)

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
            page.goto(url)
            status = page.locator("#ffinit-status")
            page.wait_for_selector('#ffinit-status[data-attempt="0"]', timeout=60_000)
            first = status.inner_text()
            assert "window 0" in first and ("SUCCESS" in first or "FAILED" in first)
            assert "Synthetic data, emulated model" in page.content()
            # move the window slider three steps: auto-run posts the new window
            slider = page.get_by_role("slider").first
            slider.focus()
            for _ in range(3):
                slider.press("ArrowRight")
            page.wait_for_function(
                "document.querySelector('#ffinit-status')?.innerText.includes('window 3')",
                timeout=60_000,
            )
            after_slider = status.inner_text()
            assert after_slider != first
            attempt = int(status.get_attribute("data-attempt"))
            # Run re-runs the same window: a new attempt number
            page.get_by_role("button", name="Run", exact=True).click()
            page.wait_for_function(
                f"Number(document.querySelector('#ffinit-status')?.dataset.attempt) > {attempt}",
                timeout=60_000,
            )
            assert "window 3" in status.inner_text()
            # the embedded Rerun web viewer, served on 127.0.0.1, has loaded its page
            frame_el = page.wait_for_selector("iframe#ffinit-rerun", timeout=30_000)
            assert frame_el.get_attribute("src").startswith(f"http://127.0.0.1:{web}/")
            frame = frame_el.content_frame()
            frame.wait_for_load_state("load", timeout=30_000)
            frame.wait_for_selector("canvas", timeout=60_000)
            assert frame.title() == "Rerun Viewer"
            time.sleep(2.0)  # let the viewer draw the recording before the screenshot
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
