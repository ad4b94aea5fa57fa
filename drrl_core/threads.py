"""One thread per process for the numeric libraries.

The control loop multiplies 7 x 7 matrices: OpenBLAS's worker threads only spin on such
sizes, and two processes of two threads each on a 2-core machine slow every step several
times over. A benchmark, a training run and each worker of a process pool therefore run
BLAS (and torch) on one thread.
"""

from __future__ import annotations

import sys


def limit_threads() -> None:
    """One thread for every numeric library that would otherwise use several."""
    import threadpoolctl

    threadpoolctl.threadpool_limits(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
