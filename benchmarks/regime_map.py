"""The regime map: where each initializer wins, one world parameter at a time (issue 27).

    python benchmarks/regime_map.py --dry-run                       # the plan and its cost
    nice -n 10 python benchmarks/regime_map.py --jobs 2             # the full map
    python benchmarks/regime_map.py --params texture,model --levels 2 --segments 1 \\
        --twins twin_room1 --no-pair --no-track --jobs 2            # a small one

Each point moves one world parameter (levels.py: the levels and which real rig shows each)
from the calibration registry's measured default of its rig, the others staying at theirs,
plus the 2-D pair texture supply x model quality. Per point and twin group (TUM-VI, EuRoC)
one reproduction run (``benchmarks/reproduce``'s ``compute``: the product's evaluation,
resumable) over pieces of the twins re-rendered at that world (cached by their render
hash); the document (docs/regimes.md, figures in docs/figures/) gives SR_init, SR (tracked),
T_tot and the linear and refined errors of every method with 90 % bootstrap intervals over
segments, the crossovers where FF and the best baseline swap, the 2-D map coloured by the
winner, and where the paper's Dong-Si errors fall on the map. The code: ``benchmarks/regime/``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from regime.cli import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
