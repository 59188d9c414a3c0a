"""Readers that turn other labs' logs into SPEC 5 recordings (``fes_gym.io.Protocol`` plus what the log adds).

``READERS`` maps a log format's name to the module that reads it; ``reader(name)`` gives its
``load(path, frequency_hz=...)``. Modules are imported on demand, so ``python -m fes_gym.datasets.ema``
runs without importing itself twice.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

READERS = {"ema": "fes_gym.datasets.ema"}


def reader(name: str) -> Callable:
    """The ``load`` function of the log format ``name`` (a key of READERS)."""
    if name not in READERS:
        raise ValueError(f"unknown log format {name!r} (known: {', '.join(READERS)})")
    return importlib.import_module(READERS[name]).load
