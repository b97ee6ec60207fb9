"""The paper's tables side by side with ours: writes docs/reproduction.md (issue 14 part 5).

    nice -n 5 python benchmarks/reproduce_paper.py --jobs 2           # full twins
    python benchmarks/reproduce_paper.py --quick --jobs 2             # 11 s / 8 s pieces
    python benchmarks/reproduce_paper.py --only 'tumvi_vggt*'         # some runs only

Every number of ours comes from the product's evaluation: ``ffinit_core.eval.runner.
run_protocol`` (the protocol of ffinit-eval, DESIGN §7) over the twins of the paper's
sequences (sample_data/twin_*, the degraded set office_01 .. outdoor_04), with the
registered methods, the emulated model (behind the prediction cache unless --no-cache), and
``write_tables`` for each run's own summary.md. A *run* is one configuration (model,
options, methods) over one group of sequences, in its own folder under the work dir; the
runner resumes it unit by unit, and a finished run (``done.json``, written last and
atomically) is skipped. The folder names carry a hash of the run's parameters and of the
core's source (NOT_NUMBERS aside), so a code change recomputes instead of mixing results.
One process pool serves every run (sessions are opened once per worker).

Tracking (issue 12): when the evaluation reports the paper's success (``success_tracked``,
Win. / Traj. ATE), SR is the paper's; before that the SR cells are today's self-declared
SR_init and are labelled so. ``--quick`` renders short pieces of every sequence into the work
dir (one 10 s segment each) and writes its own reproduction.md there: a smoke run, not
numbers to quote. The code: the package ``benchmarks/reproduce/`` (its doc says what is where).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reproduce.cli import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
