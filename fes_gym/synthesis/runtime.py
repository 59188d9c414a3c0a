"""Single-threaded BLAS for the synthesis.

The solvers' linear algebra is small (the trust-region SVD of a 1503 x 40 Jacobian): a multi-threaded
OpenBLAS gains nothing there, and on a busy machine its spinning threads took 4x the time of all the
rollouts (strategy 1: 1.4 s instead of 0.2 s; strategy 3: 24 s instead of 3 s). ``one_blas_thread()``
sets the OpenBLAS builds that numpy and scipy load to one thread for a block (as threadpoolctl does,
through each library's own ``*_set_num_threads``), and puts the previous counts back after. Where no
such library or symbol is found (another BLAS, another platform) it does nothing.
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
def one_blas_thread():
    """Run the block with every loaded OpenBLAS at one thread."""
    controls = _openblas_controls()
    before = [get() for _, get in controls]
    for set_, _ in controls:
        set_(1)
    try:
        yield len(controls)
    finally:
        for (set_, _), n in zip(controls, before):
            set_(n)


def blas_threads() -> list[int]:
    """The thread count of every loaded OpenBLAS (for tests)."""
    return [get() for _, get in _openblas_controls()]
