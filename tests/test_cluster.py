"""The engines on a real local Ray cluster (``ray.init(num_cpus=2)``, no mock), issue #17.

The truth every test holds the Ray engine to is the local engine's output on the same input
(the code path tests/test_golden.py holds to the pre-refactoring numbers): the engine decides
where a unit runs, never what it computes.

- ``ffinit-eval --engine ray`` on room1 (ff, dongsi): attempts.csv, segments.csv and the pose
  files of ``--engine local`` (timing cells aside);
- a Ray worker killed (SIGKILL, by the pid its task reported) in the middle of a unit: Ray
  retries the unit on another worker and the run gives the same outputs;
- beyond its retries a lost unit stops the run with one error naming it;
- an interrupt on the driver cancels the tasks still running (the cluster's CPUs are free
  again while the tasks were blocked for a minute), and ``--engine local`` resumes the folder
  to the same outputs;
- ``ffinit-predict --engine ray --workers 2`` (the emulator as the model): both actors take
  windows, and the cache holds the files of a local run, byte for byte; more workers than
  the cluster holds are refused (they would wait forever);
- a real SIGINT to a driver waiting on the cluster: exit 130 with the resume hint.

One Ray instance serves the module (start-up takes seconds); at the end every process of it
must be gone (``ps``).
"""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from app import cli_eval, cli_predict
from ffinit_core.eval.engine import ClusterError, LocalEngine, RayEngine
from ffinit_core.eval.report import write_tables
from ffinit_core.eval.runner import run_protocol
from ffinit_core.eval.source import PipelineSource
from ffinit_core.models.cache import verify_cache

ray = pytest.importorskip("ray", reason="ray is the [cluster] extra (tests/run.sh installs it)")

METHODS = ["ff", "dongsi"]
EVAL_ARGS = ["--seq", "room1", "--methods", ",".join(METHODS), "--no-progress", "--no-track"]
TIMING_COLUMNS = ("time_ms", "timing_ms", "mean_attempt_ms")
PREDICT_ARGS = ["--seq", "room1", "--model", "emulator:vggt", "--limit", "6", "--quiet"]


# ------------------------------------------------------------------------------- the cluster
def _processes() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, command line) of every process (``ps``)."""
    out = subprocess.run(["ps", "-ww", "-eo", "pid=,ppid=,args="], capture_output=True, text=True)
    procs = {}
    for line in out.stdout.splitlines():
        parts = line.split(None, 2)
        if len(parts) >= 2:
            procs[int(parts[0])] = (int(parts[1]), parts[2] if len(parts) > 2 else "")
    return procs


def _session_processes(session: str) -> set[int]:
    """The processes of one Ray session: those naming its folder, and their descendants
    (the workers, ``ray::...``, are children of the raylet)."""
    procs = _processes()
    found = {pid for pid, (_, args) in procs.items() if session in args}
    grew = True
    while grew:
        kids = {pid for pid, (ppid, _) in procs.items() if ppid in found} - found
        found |= kids
        grew = bool(kids)
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


@pytest.fixture(scope="module")
def cluster():
    """One local Ray instance with 2 CPUs for the module; no process of it outlives it."""
    ray.init(address="local", num_cpus=2, include_dashboard=False,
             object_store_memory=100 * 2**20, logging_level="warning")  # fmt: skip
    # the test sources below are defined here: ship them by value to the workers
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    session = Path(ray._private.worker._global_node.get_session_dir_path()).name
    try:
        yield SimpleNamespace(address=ray.get_runtime_context().gcs_address, session=session)
    finally:
        pids = _session_processes(session)
        ray.shutdown()
        deadline = time.monotonic() + 30
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        left = sorted(p for p in pids if _alive(p))
        assert pids and not left, f"Ray processes left after shutdown: {left}"


def _free_cpus(timeout_s: float) -> float:
    """The cluster's available CPUs once they are all free again (or after timeout_s)."""
    deadline = time.monotonic() + timeout_s
    while True:
        free = ray.available_resources().get("CPU", 0.0)
        if free >= 2.0 or time.monotonic() > deadline:
            return free
        time.sleep(0.1)


# ------------------------------------------------------------------------------- comparisons
def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS}
                for r in csv.DictReader(fh)]  # fmt: skip


def _same_cell(a: str, b: str) -> bool:
    """Equal text, or numbers equal to 1e-9 relative: the emulator's threaded reductions are
    not bit-stable between processes (tests/test_no_torch.py), 10 printed digits may round
    either way."""
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    except ValueError:
        return a == b


def assert_same_outputs(got: Path, want: Path) -> None:
    for name in ("attempts.csv", "segments.csv"):
        g, w = _rows(got / name), _rows(want / name)
        assert len(g) == len(w) > 0, name
        for i, (gr, wr) in enumerate(zip(g, w, strict=True)):
            assert gr.keys() == wr.keys(), name
            bad = [k for k in wr if not _same_cell(gr[k], wr[k])]
            assert not bad, f"{name} row {i}: {[(k, gr[k], wr[k]) for k in bad]}"
    poses = sorted(p.relative_to(want) for p in (want / "trajectories").rglob("*.tum"))
    assert poses and sorted(p.relative_to(got) for p in (got / "trajectories").rglob("*.tum")) \
        == poses  # fmt: skip
    for rel in poses:
        g, w = np.loadtxt(got / rel), np.loadtxt(want / rel)
        assert g.shape == w.shape and np.allclose(g, w, rtol=1e-9, atol=1e-9), rel


@pytest.fixture(scope="module")
def local_eval(tmp_path_factory):
    """``ffinit-eval --engine local`` on room1 (ff, dongsi): the reference outputs."""
    out = tmp_path_factory.mktemp("eval_local")
    assert cli_eval.main([*EVAL_ARGS, "--out", str(out)]) == 0
    assert len(_rows(out / "segments.csv")) == 6  # 3 segments x 2 methods
    return out


# ------------------------------------------------------------------------------- test sources
@dataclass(frozen=True)
class GatedSource(PipelineSource):
    """The real pipeline, with a gate in front of attempts at or after ``gate_from_ns``: such
    an attempt writes ``<pid>.pid`` into ``flags`` and waits (up to a minute) for
    ``flags/open``; every attempt that runs appends its process id to ``flags/calls``."""

    flags: str = ""
    gate_from_ns: int = 0

    def attempt_fn(self, label, method, observers=()):
        inner = PipelineSource.attempt_fn(self, label, method, observers)
        flags = Path(self.flags)

        def attempt(t_new_ns: int):
            if t_new_ns >= self.gate_from_ns and not (flags / "open").exists():
                (flags / f"{os.getpid()}.pid").write_text(str(t_new_ns))
                deadline = time.monotonic() + 60
                while not (flags / "open").exists() and time.monotonic() < deadline:
                    time.sleep(0.02)
            with open(flags / "calls", "a") as fh:
                fh.write(f"{os.getpid()}\n")
            return inner(t_new_ns)

        return attempt


def _room1_source(flags: Path, gate_from_s: float) -> tuple[GatedSource, str]:
    plain = PipelineSource(model="vggt")
    label = plain.register("room1")
    t0 = int(plain.frame_times(label)[0])
    src = GatedSource(model="vggt", flags=str(flags), gate_from_ns=t0 + int(gate_from_s * 1e9))
    src.register("room1")
    return src, label


def _kill_first_gated(flags: Path, killed: dict, open_gate: bool = True) -> threading.Thread:
    """A thread that SIGKILLs the first worker reporting its pid at the gate, then opens the
    gate (``open_gate``)."""

    def killer() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            pids = sorted(flags.glob("*.pid"))
            if pids:
                pid = int(pids[0].stem)
                killed["pid"], killed["cmd"] = pid, Path(f"/proc/{pid}/cmdline").read_bytes()
                os.kill(pid, signal.SIGKILL)
                break
            time.sleep(0.02)
        if open_gate:
            (flags / "open").write_text("")

    thread = threading.Thread(target=killer)
    thread.start()
    return thread


# ------------------------------------------------------------------------------- eval
def test_eval_on_ray_gives_the_rows_of_a_local_run(cluster, local_eval, tmp_path):
    out = tmp_path / "ray"
    assert cli_eval.main([*EVAL_ARGS, "--out", str(out), "--engine", "ray"]) == 0
    assert_same_outputs(out, local_eval)


def test_a_killed_worker_is_retried_and_the_run_finishes(cluster, local_eval, tmp_path):
    flags = tmp_path / "flags"
    flags.mkdir()
    src, label = _room1_source(flags, gate_from_s=0.0)  # every unit waits at the gate
    killed: dict = {}
    thread = _kill_first_gated(flags, killed)  # a worker dies in the middle of a unit
    try:
        out = tmp_path / "ray"
        with RayEngine(max_retries=2) as engine:
            run = run_protocol(out, [label], METHODS, src, engine=engine, progress=False)
    finally:
        thread.join()
    assert killed and killed["pid"] != os.getpid() and b"ray::" in killed["cmd"]
    assert not _alive(killed["pid"])
    calls = [int(x) for x in (flags / "calls").read_text().split()]
    # every attempt of the run was made once by a surviving worker, the killed one made none
    assert len(calls) == len(run.attempts) == 6 and killed["pid"] not in calls
    assert run.computed_units == 3
    write_tables(out, run.segments, run.attempts, METHODS)
    assert_same_outputs(out, local_eval)


def test_a_unit_lost_beyond_its_retries_is_one_clear_error(cluster, tmp_path):
    flags = tmp_path / "flags"
    flags.mkdir()
    src, label = _room1_source(flags, gate_from_s=0.0)
    killed: dict = {}
    thread = _kill_first_gated(flags, killed, open_gate=False)  # the others stay blocked
    try:
        with RayEngine(max_retries=0) as engine, pytest.raises(ClusterError) as err:
            run_protocol(tmp_path / "out", [label], METHODS, src, engine=engine, progress=False)
    finally:
        thread.join()
    assert killed and b"ray::" in killed["cmd"]
    msg = str(err.value)
    assert "room1 segment" in msg and "0 retries" in msg and "rerun to resume" in msg, msg
    # the units still blocked at the gate (for a minute) were cancelled with the run
    assert _free_cpus(timeout_s=20.0) == 2.0
    (flags / "open").write_text("")


def test_an_interrupt_cancels_the_cluster_work_and_local_resumes(cluster, local_eval, tmp_path):
    flags = tmp_path / "flags"
    flags.mkdir()
    src, label = _room1_source(flags, gate_from_s=10.0)  # segments 1 and 2 wait a minute
    out = tmp_path / "out"

    def interrupt(unit, recs) -> None:
        raise KeyboardInterrupt  # Ctrl-C once segment 0 is written

    with RayEngine() as engine, pytest.raises(KeyboardInterrupt):
        run_protocol(out, [label], METHODS, src, engine=engine, progress=False,
                     on_unit=interrupt)  # fmt: skip
    # the two blocked units were cancelled, not left running: both CPUs are free at once
    assert _free_cpus(timeout_s=20.0) == 2.0
    assert len(list(flags.glob("*.pid"))) >= 1  # a gated unit was running when interrupted
    (flags / "open").write_text("")
    plain = PipelineSource(model="vggt")
    plain.register("room1")
    run = run_protocol(out, [label], METHODS, plain, engine=LocalEngine(1), progress=False)
    assert (run.resumed_units, run.computed_units) == (1, 2)
    write_tables(out, run.segments, run.attempts, METHODS)
    assert_same_outputs(out, local_eval)


def test_ctrl_c_exits_130_with_the_hint(cluster, tmp_path):
    """A real SIGINT to a driver blocked on the cluster: exit 130, the resume hint."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "app.cli_eval", *EVAL_ARGS, "--out", str(out),
           "--engine", "ray", "--ray-address", cluster.address]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out / "attempts.csv").exists() and time.monotonic() < deadline:
        time.sleep(0.05)  # the log exists: the driver is submitting the units
    time.sleep(0.5)  # new workers need seconds to import and open room1: units are running
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted; rerun the same command to resume" in err
    assert "Traceback" not in err
    assert _free_cpus(timeout_s=20.0) == 2.0


# ------------------------------------------------------------------------------- predict
def test_predict_on_ray_fills_the_cache_of_a_local_run(cluster, tmp_path, capsys):
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert cli_predict.main([*PREDICT_ARGS, "--out", str(local)]) == 0
    argv = [*PREDICT_ARGS, "--out", str(remote), "--engine", "ray", "--workers", "2"]
    capsys.readouterr()
    assert cli_predict.main(argv) == 0
    summary = capsys.readouterr().out
    assert "6 windows on 2 workers, 6 computed" in summary, summary  # both actors took windows
    files = sorted(p.name for p in local.iterdir())
    assert len(files) == 6 and sorted(p.name for p in remote.iterdir()) == files  # no tmp left
    for name in files:
        assert (remote / name).read_bytes() == (local / name).read_bytes(), name
    assert verify_cache(remote) == []


def test_workers_beyond_the_cluster_are_refused(cluster, tmp_path, capsys):
    argv = [*PREDICT_ARGS, "--out", str(tmp_path / "c"), "--engine", "ray"]
    for extra, needle in (
        (["--workers", "3"], "workers"),  # 2 CPUs hold 2 CPU actors
        (["--gpus-per-worker", "1"], "gpus-per-worker"),  # no GPU here: would wait forever
    ):
        capsys.readouterr()
        assert cli_predict.main([*argv, *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
