"""ffinit-viz: the visual debugger (viser panel + embedded Rerun viewer), or a headless run.

    ffinit-viz --seq room1                      # prints one URL; opens nothing unless --open
    ffinit-viz --seq room1 --record out.rrd --all   # every window, no browser, one .rrd

Every option of the table is a starting value (``--K 50 --grid 2 --no-ransac``, see
``--describe``). Known errors (bad data, bad option, port in use, existing --record file)
print one line and exit 2 (the launcher's boundary). Servers bind 127.0.0.1 unless --host
says otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import io
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from pathlib import Path
from typing import Any

from app.cli_common import OneLineParser, add_option_arguments, launch, option_overrides
from app.recording import recordings_dir
from app.rerun_stream import IMAGE_SCALE, MAX_POINTS
from ffinit_core.errors import ConfigError, FFInitError


def _port(text: str) -> int:
    """argparse type of the port options: an integer in 1..65535."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number from 1 to 65535, got {text!r}")
    return port


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="ffinit-viz", description=__doc__.split("\n")[0])
    p.add_argument(
        "--seq", default="room1", help="sample name (room1), real name under --data-root, or a path"
    )
    p.add_argument("--data-root", default=None, help="folder holding real sequences")
    p.add_argument(
        "--host", default="127.0.0.1", help="address the servers bind (default 127.0.0.1)"
    )
    p.add_argument("--port", type=_port, default=8080, help="viser page port")
    p.add_argument("--rerun-port", type=_port, default=9876, help="Rerun gRPC port (data)")
    p.add_argument("--rerun-web-port", type=_port, default=9090, help="Rerun web viewer port")
    p.add_argument("--no-rerun", action="store_true", help="do not start the Rerun viewer")
    p.add_argument("--record", type=Path, default=None, help="write the session's .rrd here")
    p.add_argument(
        "--record-dir",
        type=Path,
        default=None,
        help="folder of the panel's Save recording (default: the user data folder, "
        "$XDG_DATA_HOME/ffinit/recordings or ~/.local/share/ffinit/recordings)",
    )
    p.add_argument("--all", action="store_true", help="headless: run every window into --record")
    p.add_argument("--open", action="store_true", help="open the page in a browser")
    p.add_argument("--cache", default=None, help="prediction cache folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing --record file")
    p.add_argument(
        "--start-window", type=int, default=0, help="index of the window shown first (0-based)"
    )
    p.add_argument(
        "--points-stride",
        type=int,
        default=8,
        help="every n-th point-map pixel goes to world/points/all (file size)",
    )
    p.add_argument(
        "--max-points",
        type=int,
        default=MAX_POINTS,
        help=f"at most this many points in world/points/all, thinned evenly (default {MAX_POINTS})",
    )
    p.add_argument(
        "--image-scale",
        type=float,
        default=IMAGE_SCALE,
        help="keyframe images in Rerun at this share of the model grid, 0 < s <= 1 "
        f"(default {IMAGE_SCALE}; 1: full resolution)",
    )
    p.add_argument(
        "--overview",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="run the sequence overview in the background",
    )
    p.add_argument(
        "--track",
        action="store_true",
        help="start with the track toggle on: the VIO from every success (path, Traj. ATE)",
    )
    p.add_argument(
        "--viewer-marker",
        action="store_true",
        help="log the attempt number as a small image (measuring how far the viewer trails)",
    )
    add_option_arguments(p)
    return p


def port_free(host: str, port: int) -> bool:
    """True when ``port`` can be bound on ``host``; FFInitError when ``host`` itself is bad."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except socket.gaierror as exc:
            raise FFInitError(
                f"--host {host}: expected an IPv4 address or host name ({exc})"
            ) from None
        except OSError as exc:
            if exc.errno == errno.EADDRNOTAVAIL:
                raise FFInitError(
                    f"--host {host}: expected an address of this machine ({exc})"
                ) from None
            return False
    return True


def _check_ports(host: str, ports: dict[str, int]) -> None:
    for flag, port in ports.items():
        if not port_free(host, port):
            raise FFInitError(f"port {port} on {host} is in use: pick another with {flag} <port>")


def _wait_port(host: str, port: int, timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return True
        time.sleep(0.1)
    return False


def rerun_binary() -> str:
    import rerun_cli

    return str(Path(rerun_cli.__file__).parent / "rerun")


#: What the viewer's server keeps for a viewer that connects later (a page reload): the
#: newest attempts, sent newest first, so a reload shows the current attempt at once.
SERVER_MEMORY_LIMIT = "128MiB"

#: prctl option: the signal the kernel sends this process when its parent dies (Linux).
PR_SET_PDEATHSIG = 1


def _die_with_parent(parent_pid: int):
    """preexec_fn of the Rerun child: the kernel SIGKILLs it when the app dies, however
    hard (kill -9, a test failing mid-way), so no ``rerun --serve-web`` outlives the app
    holding its ports. The signal follows the death of the *thread* that started the child:
    start_rerun_server is called from the main thread. The parent may already be gone
    before prctl runs: then the child ends itself."""

    def set_death_signal() -> None:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() != parent_pid:
            os._exit(1)

    return set_death_signal


def start_rerun_server(host: str, grpc_port: int, web_port: int) -> subprocess.Popen:
    """The wheel's ``rerun`` serving the web viewer and gRPC, both bound to ``host``."""
    cmd = [
        rerun_binary(),
        "--serve-web",
        "--bind",
        host,
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
        "--server-memory-limit",
        SERVER_MEMORY_LIMIT,
        "--newest-first",
    ]
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        preexec_fn=_die_with_parent(os.getpid()) if sys.platform.startswith("linux") else None,
    )
    if not (_wait_port(host, grpc_port) and _wait_port(host, web_port)):
        proc.terminate()
        raise FFInitError(f"the Rerun viewer did not start on {host}:{grpc_port}/{web_port}")
    return proc


def _browser_host(host: str) -> str:
    return socket.gethostname() if host in ("0.0.0.0", "::", "") else host


def rerun_urls(host: str, grpc_port: int, web_port: int) -> tuple[str, str]:
    """(gRPC url for the SDK, web viewer url connected to it)."""
    grpc = f"rerun+http://{host}:{grpc_port}/proxy"
    shown = f"rerun+http://{_browser_host(host)}:{grpc_port}/proxy"
    return (
        grpc,
        f"http://{_browser_host(host)}:{web_port}/?url={urllib.parse.quote(shown, safe='')}",
    )


def _session(args: argparse.Namespace, sink: Any):
    """The initializer session on --seq with the command line's starting values, checked now:
    every option, the model (an unknown --model or a missing --cache), the window length."""
    from app.caches import app_session
    from ffinit_core.camera import model_grid_for
    from ffinit_core.session import load_sequence

    overrides = option_overrides(args)  # bad options before the sequence loads (renders)
    sequence = load_sequence(args.seq, args.data_root)
    grid = model_grid_for(sequence)
    if sink is not None:
        sink.sequence, sink.grid = sequence, grid
    session = app_session(sequence, base=overrides, config_file=args.config, cache_dir=args.cache)
    config = session.config()
    session.model(config)
    if len(session.attempt_times()) == 0:
        raise ConfigError(
            "window",
            config.window.window_s,
            f"a window shorter than {sequence.name} ({sequence.duration_s:.2f} s)",
        )
    return session


def main_record_all(args: argparse.Namespace) -> int:
    """Every window of the sequence, no browser, into one .rrd (renamed once closed)."""
    from app.overview import config_id, counts, entry_of
    from app.recording import new_stream
    from app.rerun_sink import RerunSink
    from app.worker import run_request
    from ffinit_core.io.atomic import atomic_path
    from layouts.blueprints import overview

    rec = new_stream(file=True)
    target = Path(args.record)
    with atomic_path(target, suffix=".rrd.tmp") as tmp:
        rec.save(tmp, default_blueprint=overview())
        try:
            sink = RerunSink(rec, live=False, **_sink_options(args))
            session = _session(args, sink)
            n = len(session.attempt_times())
            options = session.config().to_dict()
            cid = config_id(options)
            sink.log_overview_config(cid, options)
            entries = []
            for i in range(n):
                out = run_request(session, i, {}, sink=sink, attempt=i)
                entry = entry_of(i, out.t_new_ns, out.result, cid)
                sink.log_overview_entry(
                    out.t_new_ns, entry.outcome, entry.reason, entry.gravity_deg, cid
                )
                entries.append(entry)
        finally:  # closed before the temporary file is renamed or removed (else it reappears)
            rec.flush()
            rec.disconnect()
        tmp.chmod(0o644)
    c = counts(entries)
    summary = ", ".join(f"{k} {v}" for k, v in c.items() if v)
    print(f"{target}: {n} attempts ({summary})")
    return 0


def _stop_on_sigterm() -> None:
    """SIGTERM (``kill``) ends the session like Ctrl-C: --record saved, Rerun server stopped
    (without this the ``rerun`` child process outlived the app and kept its ports)."""

    def stop(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, stop)


def main_interactive(args: argparse.Namespace) -> int:
    import rerun as rr
    import viser

    from app.recording import RecordingBook, new_stream
    from app.rerun_sink import RerunSink
    from app.viser_panel import VizPanel
    from layouts.blueprints import overview

    ports = {"--port": args.port}
    if not args.no_rerun:
        ports.update({"--rerun-port": args.rerun_port, "--rerun-web-port": args.rerun_web_port})
    if len(set(ports.values())) != len(ports):
        raise FFInitError(f"ports must differ, got {ports}")
    _check_ports(args.host, ports)
    _stop_on_sigterm()
    book = RecordingBook()
    proc = None
    rec = new_stream(book.recording_id)
    viewer_url = None
    if not args.no_rerun:
        proc = start_rerun_server(args.host, args.rerun_port, args.rerun_web_port)
        grpc_url, viewer_url = rerun_urls(args.host, args.rerun_port, args.rerun_web_port)
        rec.set_sinks(rr.GrpcSink(grpc_url), default_blueprint=overview(marker=args.viewer_marker))
    # Without the viewer the stream has no sink and would buffer every attempt: book only.
    live = rec if proc is not None else None
    sink = RerunSink(
        live, book=book, marker=args.viewer_marker, **_sink_options(args),
        layout=lambda n: overview(num_keyframes=n, marker=args.viewer_marker),
    )  # fmt: skip
    record_dir = args.record_dir or recordings_dir()
    server = panel = None
    try:
        session = _session(args, sink)  # options checked first: a bad one is the only line
        print(f"ffinit-viz: Save recording writes to {record_dir.resolve()}", file=sys.stderr)
        with contextlib.redirect_stdout(io.StringIO()):  # the page URL is the one line printed
            server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
        if server.get_port() != args.port:  # viser moves on to a free port by itself
            raise FFInitError(
                f"port {args.port} on {args.host} is in use: pick another with --port <port>"
            )
        panel = VizPanel(
            server,
            session,
            sink=sink,
            book=book,
            window_index=args.start_window,
            rerun_viewer_url=viewer_url,
            save_path=args.record,
            record_dir=record_dir,
            force=args.force,
            overview=args.overview,
            track=args.track,
        )
        url = f"http://{_browser_host(args.host)}:{args.port}/"
        print(url, flush=True)
        if args.open:
            import webbrowser

            webbrowser.open(url)
        panel.request_run()
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        if panel is not None:
            if args.record is not None:
                panel.save()
            panel.close()
        if server is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                server.stop()
        rec.flush()
        rec.disconnect()  # before the server goes: no "connection severed" on exit
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)
    return 0


def _sink_options(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "points_stride": args.points_stride,
        "max_points": args.max_points,
        "image_scale": args.image_scale,
    }


def run(args: argparse.Namespace) -> int:
    if args.points_stride < 1:
        raise ConfigError("points-stride", args.points_stride, "a pixel stride of 1 or more")
    if args.max_points < 1:
        raise ConfigError("max-points", args.max_points, "a number of points of 1 or more")
    if not 0.0 < args.image_scale <= 1.0:
        raise ConfigError("image-scale", args.image_scale, "a share of the model grid in (0, 1]")
    if args.record is not None and args.record.exists() and not args.force:
        raise FFInitError(f"--record {args.record} exists: choose another path or add --force")
    if not args.all:
        return main_interactive(args)
    if args.record is None:
        raise FFInitError("--all writes a recording: give --record <file.rrd>")
    try:
        return main_record_all(args)
    except KeyboardInterrupt:
        print(f"ffinit-viz: interrupted, {args.record} not written", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    return launch("ffinit-viz", build_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
