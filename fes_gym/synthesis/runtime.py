"""Thread pools for the synthesis and the MPC, set once by the caller for a block of work.

The solvers' linear algebra is small (the trust-region SVD of a 541 x 40 Jacobian): a multi-threaded
OpenBLAS gains nothing there, and on a busy machine its spinning threads took 4x the time of all the
rollouts (strategy 1: 1.4 s instead of 0.2 s; strategy 3: 24 s instead of 3 s). An MPC re-plan is a
few short rollouts, for which numba's thread pool costs more than it gives (17-40 ms instead of 4 ms a
re-plan on a busy 2-core machine). The solvers and the controller therefore leave the thread settings
alone; a caller that runs many of them wraps the whole block in ``single_threaded()`` (as
``lab.synthesis.study``, ``python -m fes_gym.synthesize``, ``lab.agents.evaluation`` and the residual
agent's plans, ``agents.oracle.OracleReplay.synthesised``, do: 5-90 s a plan without it, 0.2-2.5 s with
it, on a busy 2-core machine), which sets numba and the OpenBLAS builds that numpy and scipy load (as
threadpoolctl does, through each library's own ``*_set_num_threads``) to one thread and puts the previous
counts back after. Where no such library or symbol is found (another BLAS, another platform) the BLAS part
does nothing.
"""

from __future__ import annotations

import ctypes
from contextlib import contextmanager
from functools import lru_cache

# (setter, getter) pairs of the OpenBLAS builds shipped with numpy (64-bit ints) and scipy
_SYMBOLS = (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
            ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
            ("openblas_set_num_threads", "openblas_get_num_threads"))


@lru_cache(maxsize=1)
def _openblas_controls() -> tuple:
    """(set, get) of every OpenBLAS loaded in this process (Linux: read from /proc/self/maps)."""
    import numpy  # noqa: F401  (load the libraries first)
    import scipy.linalg  # noqa: F401

    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line})
    except OSError:
        return ()
    controls = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in _SYMBOLS:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                setter.argtypes, setter.restype, getter.restype = [ctypes.c_int], None, ctypes.c_int
                controls.append((setter, getter))
                break
    return tuple(controls)


@contextmanager
def single_threaded():
    """Run the block with numba and every loaded OpenBLAS at one thread; the previous counts are put
    back after. Nested blocks find the counts at one already and change nothing."""
    import numba

    controls = _openblas_controls()
    before = [get() for _, get in controls]
    numba_before = numba.get_num_threads()
    for (set_, _), n in zip(controls, before):
        if n != 1:
            set_(1)
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(numba_before)
        for (set_, _), n in zip(controls, before):
            if n != 1:
                set_(n)


def blas_threads() -> list[int]:
    """The thread count of every loaded OpenBLAS (for tests)."""
    return [get() for _, get in _openblas_controls()]
