"""Without ray (the optional [cluster] extra) the core and the app import and run.

A subprocess installs a meta-path finder that refuses ``ray``, as on a machine where it is
not installed, imports every module of ``ffinit_core`` and ``app``, runs ``ffinit-eval`` with
the local engine on a rendered 3 s sequence (its segments must all be in segments.csv), and
asks both CLIs for ``--engine ray``: one line naming what to install, exit code 2.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import contextlib, csv, importlib, importlib.abc, io, json, pkgutil, sys

class _NoRay(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "ray":
            raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)", name=name)
        return None

sys.meta_path.insert(0, _NoRay())
import ffinit_core, app
names = []
for pkg in (ffinit_core, app):
    for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(info.name)
        names.append(info.name)
from app import cli_eval, cli_predict

def run(main, argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue().strip()

seq, out = sys.argv[1], sys.argv[2]
common = ["--seq", seq, "--no-progress", "--methods", "ff", "--segment", "1.5"]
local = run(cli_eval.main, [*common, "--out", out])
with open(out + "/segments.csv") as fh:
    segments = [(r["method"], r["segment"]) for r in csv.DictReader(fh)]
eval_ray = run(cli_eval.main, [*common, "--out", out + "_ray", "--engine", "ray"])
predict_ray = run(cli_predict.main, ["--seq", seq, "--model", "emulator:vggt", "--out",
                                     out + "_cache", "--engine", "ray", "--quiet"])
print(json.dumps({"modules": names, "ray_imported": "ray" in sys.modules, "local": local,
                  "segments": segments, "eval_ray": eval_ray, "predict_ray": predict_ray}))
"""


def test_everything_runs_without_ray(sim_dir, tmp_path):
    seq = sim_dir(duration_s=3.0)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(seq), str(tmp_path / "out")],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert {"ffinit_core.eval.engine", "ffinit_core.eval.runner", "app.cli_eval"} <= set(
        got["modules"]
    )
    assert not got["ray_imported"]
    assert got["local"][0] == 0, got["local"]
    assert got["segments"] == [["ff", "0"], ["ff", "1"]]  # 3 s in segments of 1.5 s
    for code, err in (got["eval_ray"], got["predict_ray"]):
        assert code == 2 and len(err.splitlines()) == 1, err
        assert "engine" in err and 'pip install "ffinit[cluster]"' in err, err
    assert not (tmp_path / "out_cache").exists()  # refused before any work
