import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).parent.parent


def _source_digest() -> str:
    digest = hashlib.sha256()
    for path in sorted((ROOT / "fes_gym").rglob("*.py")):
        digest.update(path.relative_to(ROOT).as_posix().encode() + path.read_bytes())
    return digest.hexdigest()[:16]


# Numba's cache=True checks only the timestamp of the file that holds a kernel, not of the equations it calls:
# after an edit of fes_gym/model/equations.py a stale kernel would run. A cache folder per source state avoids it
# (subprocesses of the tests inherit it).
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache" / _source_digest()))
# one pytest worker per core (make test-fast, make test): torch's own thread pool would oversubscribe them (a CAPS
# training test took 5x as long beside another worker)
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
# the residual agent's plans (agents.plans) in the tests' own cache, not the user's
os.environ.setdefault("FES_GYM_PLAN_CACHE", str(ROOT / ".pytest_cache" / "plans"))


def random_protocol(rng: np.random.Generator, duration_s: float = 4.0, dt_s: float = 0.01, hamstrings: bool = True):
    """Blocks of pulse trains at random PW (and rests) for each muscle, sampled at dt_s."""
    t = np.round(np.arange(0.0, duration_s + dt_s / 2, dt_s), 10)
    pws = []
    for _ in range(2 if hamstrings else 1):
        edges = np.sort(rng.uniform(0, duration_s, 6))
        levels = rng.uniform(0, 420, 7) * (rng.uniform(size=7) > 0.3)
        pws.append(levels[np.searchsorted(edges, t)])
    if not hamstrings:
        pws.append(np.zeros_like(t))
    return t, np.round(pws[0]), np.round(pws[1])


@pytest.fixture
def rng():
    return np.random.default_rng(20150227)
