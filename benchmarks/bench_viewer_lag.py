"""How far the Rerun viewer trails the panel while a user scrubs, and what a reload shows.

Starts ``ffinit-viz --viewer-marker`` (the code of ``--root``, default this tree) on
``--seq`` and opens, in Debian chromium (playwright, never downloaded), its panel (one
thread: moves the window slider one step every ``1 / --rate`` seconds for ``--seconds`` and
reads the status' ``data-attempt`` four times a second) and the Rerun viewer page the panel
embeds (another thread and renderer process: the attempt it draws, decoded from the marker
image of app/viewer_marker.py in a screenshot, as often as the viewer renders; the panel's
own iframe is not loaded, so one viewer takes the stream, as for a user). Printed: the lag
in attempts (status - viewer) at every viewer sample, the lag in seconds of every attempt
the viewer drew (first drawn - first shown by the status), the time the viewer needs to
catch up once the scrubbing stops, and after a page reload the first attempt the viewer
draws and how long until it draws the current one. ``--session DIR``: the app also runs
with ``--record DIR/session-<tree>.rrd`` (saved at its Ctrl-C: the whole session of the
scrub and the reload), and its size per attempt is printed.

    python benchmarks/bench_viewer_lag.py --seconds 30
    python benchmarks/bench_viewer_lag.py --against main --seconds 30   # before / after
    python benchmarks/bench_viewer_lag.py --root /tmp/before --seconds 60   # another tree
    python benchmarks/bench_viewer_lag.py --against 5006eb4 --seconds 30 --session /tmp/lag

``--against REV`` measures REV (a temporary git worktree, bench_speed.old_tree) and then this
tree in the same invocation, each with its load average (os.getloadavg) at the start and
the end: the machine is shared, so only a before / after of one run compares. REV needs the
marker (``--viewer-marker``, on main since issue 18).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.parse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking"]
#: Limit of every wait (s): the app's first attempt, the viewer's first drawing, the
#: catch-up, the reload (a loaded 2-core machine compiles and draws the viewer slowly).
WAIT_S = 600.0


def viewer_attempt(page, read_marker) -> int | None:
    """The attempt the viewer page draws (its marker), from a screenshot."""
    from PIL import Image
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        png = page.screenshot(animations="allow", caret="initial", timeout=60_000)
    except PlaywrightTimeout:  # the viewer's page drew nothing for a minute (busy)
        return None
    return read_marker(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")))


def rss_mb(pid: int) -> dict[str, float]:
    """RSS (MB) of the app and of its Rerun server child (``app``, ``rerun``, ``total``)."""
    import psutil

    app = psutil.Process(pid)
    rerun = sum(c.memory_info().rss for c in app.children(recursive=True))
    out = {"app": app.memory_info().rss / 1e6, "rerun": rerun / 1e6}
    out["total"] = out["app"] + out["rerun"]
    return {k: round(v, 1) for k, v in out.items()}


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    return float(np.percentile(values, q))


def _panel(url: str, web: int, seconds: float, rate: float, log: list, done: threading.Event):
    """Thread 1: the panel page scrubs (one slider step every 1 / rate s) and records the
    status' data-attempt (time, attempt) four times a second until ``done``."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        ctx = browser.new_context(viewport={"width": 1100, "height": 1000})
        # the panel's embedded viewer is not loaded: exactly one viewer takes the stream
        ctx.route(f"http://127.0.0.1:{web}/**", lambda route: route.abort())
        page = ctx.new_page()
        page.goto(url)
        page.wait_for_selector('#ffinit-status[data-attempt="0"]', timeout=WAIT_S * 1e3)
        log.append(("ready", time.monotonic(), 0))
        slider = page.get_by_role("slider").first
        started = None
        next_step = None
        while not done.is_set():
            now = time.monotonic()
            if started is None and any(e[0] == "go" for e in log):
                started = next_step = now
            if started is not None and now - started < seconds and now >= next_step:
                slider.focus()
                slider.press("ArrowRight")
                log.append(("step", now, 0))
                next_step += 1.0 / rate
            if (
                started is not None
                and now - started >= seconds
                and not any(e[0] == "stopped" for e in log)
            ):
                log.append(("stopped", now, 0))
            attempt = page.evaluate(
                "document.querySelector('#ffinit-status')?.dataset.attempt ?? null"
            )
            if attempt is not None:
                log.append(("status", time.monotonic(), int(attempt)))
            time.sleep(0.25)
        browser.close()


def measure(root: Path, seq: str, seconds: float, rate: float, reload: bool,
            session: Path | None = None) -> dict:  # fmt: skip
    load0 = os.getloadavg()
    out = _measure(root, seq, seconds, rate, reload, session)
    if session is not None and session.exists():
        size, n = session.stat().st_size, max(1, out.get("attempts") or 1)
        out["session"] = {"path": str(session), "bytes": size, "attempts": n,
                          "kB_per_attempt": round(size / 1e3 / n, 1)}  # fmt: skip
    out["load"] = {"start": [round(x, 1) for x in load0],
                   "end": [round(x, 1) for x in os.getloadavg()]}  # fmt: skip
    return out


def _measure(root: Path, seq: str, seconds: float, rate: float, reload: bool,
             session: Path | None = None) -> dict:  # fmt: skip
    sys.path.insert(0, str(ROOT))
    from playwright.sync_api import sync_playwright

    from app.net import free_ports
    from app.viewer_marker import read_marker

    port, grpc, web = free_ports(3)
    cmd = [
        sys.executable, "-m", "app.cli_viz", "--seq", seq, "--port", str(port),
        "--rerun-port", str(grpc), "--rerun-web-port", str(web), "--viewer-marker",
    ]  # fmt: skip
    if session is not None:
        cmd += ["--record", str(session)]
    env = {**os.environ, "PYTHONPATH": str(root), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True, env=env)  # fmt: skip
    url = proc.stdout.readline().strip()
    out: dict = {"root": str(root), "seq": seq, "seconds": seconds, "rate": rate}
    log: list = []
    done = threading.Event()
    panel = threading.Thread(target=_panel, args=(url, web, seconds, rate, log, done))
    panel.start()
    viewer_log: list[tuple[float, int]] = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            viewer = browser.new_context(viewport={"width": 720, "height": 860}).new_page()
            deadline = time.monotonic() + WAIT_S
            while not any(e[0] == "ready" for e in log):
                if time.monotonic() > deadline:
                    raise RuntimeError("the panel never showed attempt 0")
                time.sleep(0.2)
            grpc_url = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
            viewer.goto(f"http://127.0.0.1:{web}/?url={grpc_url}")
            t_load = time.monotonic()
            while viewer_attempt(viewer, read_marker) is None:
                if time.monotonic() - t_load > WAIT_S:
                    raise RuntimeError("the viewer never drew the marker")
                time.sleep(0.5)
            out["viewer_load_s"] = time.monotonic() - t_load
            log.append(("go", time.monotonic(), 0))  # the panel starts scrubbing
            caught = None
            while True:
                v = viewer_attempt(viewer, read_marker)
                now = time.monotonic()
                if v is not None:
                    viewer_log.append((now, v))
                stop = next((e[1] for e in log if e[0] == "stopped"), None)
                if stop is not None:
                    last = max(a for k, _, a in log if k == "status")
                    if v is not None and v >= last:
                        caught = now - stop
                        break
                    if now - stop > WAIT_S:
                        break
            status = [(t, a) for k, t, a in log if k == "status"]
            first_status: dict[int, float] = {}
            for t, a in status:
                first_status.setdefault(a, t)
            first_viewer: dict[int, float] = {}
            for t, a in viewer_log:
                first_viewer.setdefault(a, t)
            stop = next(e[1] for e in log if e[0] == "stopped")
            go = next(e[1] for e in log if e[0] == "go")
            # lag in attempts at every viewer sample while scrubbing: the status then - viewer
            lags = []
            for t, v in viewer_log:
                if go <= t <= stop:
                    shown = [a for ts, a in status if ts <= t]
                    if shown:
                        lags.append(shown[-1] - v)
            delays = [first_viewer[a] - first_status[a] for a in first_viewer
                      if a in first_status and first_status[a] >= go]  # fmt: skip
            out.update(
                steps=sum(1 for e in log if e[0] == "step"),
                attempts=max(a for _, a in status) + 1,
                viewer_samples=len(viewer_log),
                attempts_drawn=len(first_viewer),
                lag_attempts={"median": _pct(lags, 50), "p90": _pct(lags, 90),
                              "max": max(lags) if lags else None},
                lag_s={"median": _pct(delays, 50), "p90": _pct(delays, 90),
                       "max": max(delays) if delays else None},
                catch_up_s=caught,
            )  # fmt: skip
            if reload:
                current = max(a for _, a in status)
                t_r = time.monotonic()
                viewer.reload()
                first = done_s = None
                while time.monotonic() - t_r < WAIT_S:
                    v = viewer_attempt(viewer, read_marker)
                    if v is not None and first is None:
                        first = (v, round(time.monotonic() - t_r, 1))
                    if v is not None and v >= current:
                        done_s = time.monotonic() - t_r
                        break
                    time.sleep(0.25)
                out["reload"] = {"current": current, "first_drawn": first,
                                 "current_after_s": done_s}  # fmt: skip
            browser.close()
        out["rss_mb"] = rss_mb(proc.pid)
    finally:
        done.set()
        panel.join(60)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30 if session is None else WAIT_S)  # --record is saved at Ctrl-C
        except subprocess.TimeoutExpired:
            proc.kill()
    return out


def summary(res: dict) -> str:
    lag, lag_s = res["lag_attempts"], res["lag_s"]
    return (
        f"{res['root']}: {res['steps']} steps, {res['attempts']} attempts, the viewer drew "
        f"{res['attempts_drawn']}; behind the status by median {lag['median']} / p90 "
        f"{lag['p90']} / max {lag['max']} attempts; an attempt reached the viewer after median "
        f"{_s(lag_s['median'])} / max {_s(lag_s['max'])} s; catch-up after the last step "
        f"{_s(res['catch_up_s'])} s; reload {res.get('reload')}; RSS MB {res.get('rss_mb')}; "
        "load average "
        f"{res['load']['start']} -> {res['load']['end']}"
        + (f"; session {res['session']}" if "session" in res else "")
    )


def _session(folder: Path | None, tree: str) -> Path | None:
    """The run's --record path in ``folder`` (a fresh file: the app refuses an existing one)."""
    if folder is None:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"session-{tree}.rrd"
    path.unlink(missing_ok=True)
    return path.resolve()


def _s(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=ROOT, help="code tree to run (default: this)")
    ap.add_argument("--against", metavar="REV", help="also measure REV first (before / after)")
    ap.add_argument("--seq", default="room1")
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to scrub")
    ap.add_argument("--rate", type=float, default=1.0, help="window steps per second")
    ap.add_argument("--no-reload", action="store_true", help="skip the page-reload check")
    ap.add_argument("--session", type=Path, metavar="DIR",
                    help="record each run's session to DIR/session-<tree>.rrd")  # fmt: skip
    args = ap.parse_args()
    runs = []
    reload = not args.no_reload
    if args.against:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from bench_speed import old_tree

        with old_tree(args.against, prefix="ffinit-lag-") as tree:
            before = measure(tree, args.seq, args.seconds, args.rate, reload,
                             _session(args.session, "before"))  # fmt: skip
        runs.append((f"before {args.against}", before))
    after = measure(args.root.resolve(), args.seq, args.seconds, args.rate, reload,
                    _session(args.session, "after"))  # fmt: skip
    runs.append(("after", after))
    for name, res in runs:
        print(json.dumps({name: res}, indent=1))
    for name, res in runs:
        print(f"{name}: {summary(res)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
