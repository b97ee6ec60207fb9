"""Wall and CPU clocks read together: on a shared machine a step's wall time depends on the
other jobs, the process CPU time (all threads, OpenCV's too) much less."""

from __future__ import annotations

import time

import numpy as np


def now() -> np.ndarray:
    """[wall, cpu] in seconds; the difference of two readings is a step's (wall, cpu)."""
    return np.array([time.perf_counter(), time.process_time()])
