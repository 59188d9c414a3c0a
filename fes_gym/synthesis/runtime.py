"""Run the synthesis command lines with single-threaded BLAS.

The solvers' linear algebra is small (the trust-region SVD of a 1503 x 40 Jacobian): a multi-threaded
OpenBLAS gains nothing there, and on a busy machine its spinning threads took 4x the time of all the
rollouts (strategy 1: 1.4 s instead of 0.2 s). BLAS reads its thread count when numpy is first
imported, so a command line re-executes itself once with the count set, unless the user set it.
"""

from __future__ import annotations

import os
import sys

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def reexec_with_one_blas_thread(module: str) -> None:
    """Replace this process by ``python -m module <same arguments>`` with BLAS at one thread, if no
    BLAS thread count is set yet; otherwise return and go on."""
    if any(v in os.environ for v in BLAS_THREAD_VARS):
        return
    env = {**os.environ, **{v: "1" for v in BLAS_THREAD_VARS}}
    sys.stdout.flush()
    os.execve(sys.executable, [sys.executable, "-m", module, *sys.argv[1:]], env)
