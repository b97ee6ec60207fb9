"""A running ``ffinit-viz`` process: what it listens on, and that it leaves no orphan.

One real app (``ffinit-viz --seq room1``, the Rerun web viewer child included) is started on
free ports. Its listening sockets, and its children's, are read from the kernel (psutil, or
``ss -ltnp`` when psutil is missing): every one must be bound to 127.0.0.1 (no --host
given). Then the app is SIGKILLed, as a failing test or the OOM killer does: its
``rerun --serve-web`` child must be gone within seconds (before the fix it stayed, with
parent PID 1, holding its ports).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.net import free_ports

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux process model"),
]


def children(pid: int) -> list[int]:
    """PIDs whose parent is pid (from /proc: no dependency)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    """Running: any of its threads not yet a zombie. The thread-group leader of a killed
    multi-threaded process (rerun) shows Z while its other threads are still exiting, and
    those still hold its sockets (a fresh-clone run under -n 2 found the web port in use)."""
    states = []
    for stat in Path(f"/proc/{pid}/task").glob("*/stat"):
        try:
            states.append(stat.read_text().rsplit(")", 1)[1].split()[0])
        except (OSError, IndexError):
            continue
    return any(state != "Z" for state in states)


def listening(pids: set[int]) -> list[tuple[int, str, int]]:
    """(pid, local address, port) of every listening TCP socket of pids."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        out = []
        for pid in pids:
            for c in psutil.Process(pid).net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    out.append((pid, c.laddr.ip, c.laddr.port))
        return out
    text = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
    out = []
    for line in text.splitlines():
        cols = line.split()
        addr, _, port = cols[3].rpartition(":")
        for pid in map(int, re.findall(r"pid=(\d+)", line)):
            if pid in pids:
                out.append((pid, addr.strip("[]"), int(port)))
    return out


@pytest.fixture(scope="module")
def viz():
    names = ("--port", "--rerun-port", "--rerun-web-port")
    ports = dict(zip(names, free_ports(3), strict=True))
    args = [a for kv in ports.items() for a in (kv[0], str(kv[1]))]
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli_viz", "--seq", "room1", "--no-overview", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    line = proc.stdout.readline()  # the one URL line, printed once the page is served
    if not line.startswith("http://"):
        proc.kill()
        pytest.fail(f"ffinit-viz did not start: {line!r} {proc.stderr.read()[-2000:]}")
    kids = children(proc.pid)
    yield proc, ports, kids
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)
    for pid in kids:  # never leave one behind, whatever the tests found
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


def test_every_listening_socket_is_on_127_0_0_1(viz):
    proc, ports, kids = viz
    assert kids, "no rerun --serve-web child found"
    assert any(b"rerun" in Path(f"/proc/{k}/cmdline").read_bytes() for k in kids)
    socks = listening({proc.pid, *kids})
    got_ports = {port for _, _, port in socks}
    assert set(ports.values()) <= got_ports, (ports, socks)  # all three servers were seen
    wrong = [s for s in socks if s[1] != "127.0.0.1"]
    assert not wrong, f"sockets not on 127.0.0.1 (no --host given): {wrong}"


def test_sigkill_of_the_app_leaves_no_rerun_child(viz):
    proc, ports, kids = viz
    rerun = [k for k in kids if b"rerun" in Path(f"/proc/{k}/cmdline").read_bytes()]
    assert rerun and all(alive(k) for k in rerun)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 15
    while any(alive(k) for k in rerun) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(k) for k in rerun), f"rerun child outlived the app: {rerun}"
    # its ports are free again (a new session can start on them): within the same seconds
    while True:
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("127.0.0.1", ports["--rerun-web-port"]))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
        time.sleep(0.1)
