"""The interactive debugger, the evaluation and the command-line tools around ffinit_core.

Importing this package pins OpenBLAS to one thread unless the caller chose otherwise: every
entry point (the ffinit-* console scripts, ``python -m app.x``) imports it before numpy, and
OpenBLAS reads the variable once, when numpy (or scipy) loads it. The linear algebra here is
on small matrices (7x7 normal equations, LM steps of ~85 unknowns): a second BLAS thread
only waits for the first and, on a loaded machine, for a core (docs/speed.md, "OpenBLAS
threads").
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
