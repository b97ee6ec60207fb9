"""Regenerate the golden outputs that tests/test_golden.py compares against.

    python tests/data/golden/make_golden.py

Runs the CLIs only (their contracts are what must not change), so the same script ran on the
code before the architecture change (tag ``pre-arch``) to produce the committed files. Timing
fields are dropped: they are the only outputs allowed to differ. Rerun it only for a change
that is meant to alter results, and say so in the commit.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: room1 windows (seconds from the first frame): spread over the 30 s sample, incl. refusals.
TIMES = (0.5, 1.0, 2.5, 3.7, 6.2, 8.9, 12.5, 15.05, 18.4, 22.65, 27.8)
METHODS = ("ff", "sc", "dongsi")
#: ffinit-eval runs: the default 10 s segments, and 2 s segments (attempts that fail too).
EVALS = {"": ["--no-track"], "_seg2": ["--segment", "2", "--no-track"]}
TIMING_COLUMNS = ("time_ms", "timing_ms", "mean_attempt_ms")


def run_json(method: str, t: float) -> dict:
    cmd = ["ffinit-run", "--seq", "room1", "--t", str(t), "--method", method, "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if out.returncode not in (0, 1):
        sys.exit(f"{' '.join(cmd)} failed: {out.stderr}")
    obj = json.loads(out.stdout)
    obj.pop("timing_ms", None)
    obj.pop("checks", None)  # not in the golden files (tests/test_golden.py)
    return obj


def strip_csv(src: Path, dst: Path) -> None:
    with src.open(newline="") as f:
        rows = list(csv.DictReader(f))
    cols = [c for c in rows[0] if c not in TIMING_COLUMNS]
    with dst.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def main() -> None:
    runs = [{"method": m, "t": t, "out": run_json(m, t)} for m in METHODS for t in TIMES]
    (HERE / "run_room1.json").write_text(json.dumps(runs, indent=1) + "\n")
    for tag, extra in EVALS.items():
        with tempfile.TemporaryDirectory() as tmp:
            cmd = ["ffinit-eval", "--seq", "room1", "--methods", ",".join(METHODS), "--out", tmp,
                   "--no-progress", *extra]  # fmt: skip
            subprocess.run(cmd, capture_output=True, text=True, check=True)
            for name in ("attempts.csv", "segments.csv"):
                strip_csv(Path(tmp) / name, HERE / f"eval_room1{tag}_{name}")
    print(f"wrote {len(runs)} runs and the eval tables to {HERE}")


if __name__ == "__main__":
    main()
