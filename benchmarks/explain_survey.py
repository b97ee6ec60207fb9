"""Causes over a sequence's windows: ffinit_core.explain on evenly spaced attempts.

    python benchmarks/explain_survey.py --seq room1 --seq lowtex --windows 24 [--method ff]

The protocol (ffinit-eval --explain) explains only the attempts that fail before a segment's
first success; this survey explains every n-th window of the sequence, failures (which
substitution makes it succeed) and successes (which one removes most of the gravity error),
and counts how often the verdict is the model and how often the IMU (biases, noise, both).
Numbers for docs/explain.md.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ffinit_core.eval.causes import IMU_CAUSES, cause_column  # noqa: E402
from ffinit_core.explain import explain_attempt  # noqa: E402
from ffinit_core.session import open_session  # noqa: E402


def survey(seq: str, windows: int, method: str, model: str) -> list:
    session = open_session(seq, base={"method": method, "model": model})
    times = session.attempt_times()
    pick = np.unique(np.linspace(0, len(times) - 1, windows).round().astype(int))
    out = []
    for i in pick:
        e = explain_attempt(session, int(times[i]))
        out.append(e)
        print(f"  {seq} t={e.t_new_s:6.2f}s {e.original.check_text():32s} -> {e.cause:12s} "
              f"{e.time_ms / 1e3:5.1f} s", flush=True)  # fmt: skip
    return out


def table(rows: list, seq: str) -> str:
    cols = ("model", "biases", "noise", "samples", "ransac", "motion", "two causes",
            "unexplained", "not attributable")  # fmt: skip
    lines = [f"| {seq} | windows | " + " | ".join(cols) + " | model / IMU |",
             "|" + "---|" * (len(cols) + 3)]  # fmt: skip
    for what, sel in (("failed", [e for e in rows if not e.original.success]),
                      ("succeeded", [e for e in rows if e.original.success])):  # fmt: skip
        c = Counter(cause_column(e.cause) for e in sel)
        imu = sum(e.cause in IMU_CAUSES for e in sel)
        model = sum(e.cause == "model" for e in sel)
        cells = " | ".join(str(c.get(k, 0)) for k in cols)
        lines.append(f"| {what} | {len(sel)} | {cells} | {model} / {imu} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seq", action="append", default=None)
    p.add_argument("--windows", type=int, default=24)
    p.add_argument("--method", default="ff")
    p.add_argument("--model", default="vggt")
    args = p.parse_args()
    tables = []
    for seq in args.seq or ["room1", "lowtex"]:
        rows = survey(seq, args.windows, args.method, args.model)
        ms = [e.time_ms for e in rows]
        tables.append(table(rows, seq) + f"\n\nmedian explanation {np.median(ms) / 1e3:.1f} s")
    print("\n\n".join(tables))


if __name__ == "__main__":
    main()
