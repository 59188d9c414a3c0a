"""Disk cache of the residual agent's feedforward plans, and the command that fills it for a training grid.

The residual agent (``agents.residual``) needs, for every leg and planned Fcm it meets, the oracle's pattern
and its per-muscle correction range: a synthesis with the PW_min on/off search, 0.2-2 s each. A randomised
training run meets some 70 grid points, so without a cache every run of every seed pays minutes of synthesis
(SAC-res then trains at a fifth of its speed). A plan is a pure function of the planned leg (every
parameter, by its ``repr``), the task and the code that computes it, so it is stored under a hash of the three:

    <cache>/<sha256>.npz   (t_s, pw_q_us, pw_h_us, range_us)

``<cache>`` is ``$FES_GYM_PLAN_CACHE``, else ``$XDG_CACHE_HOME/fes_gym/plans``, else ``~/.cache/fes_gym/plans``.
The code version hashes the source of the model, simulator and synthesis, the residual map's planning
functions and constants, and the NumPy and SciPy versions, so any change to them misses the old entries
(they are ignored, never read). Writes go to a temporary name moved into place, so parallel trainings may
share a cache.

    python -m agents.plans [--task repetitive] [--randomize first] [--workers N]
    python -m agents.plans --bench N

synthesises every grid point of a randomised training run not in the cache yet (``--randomize`` as in train.py);
``--bench N`` times N resets of the residual agent's training env (``bench_resets``) and fills nothing.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

CACHE_ENV = "FES_GYM_PLAN_CACHE"
_ROOT = Path(__file__).resolve().parent.parent
# the files a plan depends on besides the leg and the task (and, in agents.residual and agents.oracle, the
# functions and constants of _plan_code: an edit elsewhere in those files keeps the cache)
_CODE = ("fes_gym/model", "fes_gym/synthesis", "fes_gym/simulator.py", "fes_gym/kernels.py", "fes_gym/grid.py",
         "fes_gym/criteria.py", "fes_gym/envs/references.py")


def cache_dir() -> Path:
    """The folder of the cache (module docstring)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "fes_gym" / "plans"


def _plan_code() -> str:
    import inspect

    from agents import residual
    from agents.oracle import OracleReplay

    constants = (residual.RESIDUAL_RANGE_DEG, residual.SENSITIVITY_PROBE_US, residual.RESIDUAL_RANGE_US,
                 residual.STRATEGY_OF_TASK)
    sources = (residual.residual_range_us, OracleReplay.synthesised, OracleReplay.__init__)
    return repr(constants) + "".join(inspect.getsource(f) for f in sources)


@functools.cache
def code_version() -> str:
    """Hash of the source a plan depends on (``_CODE``, ``_plan_code``) and of the NumPy and SciPy versions."""
    import scipy

    digest = hashlib.sha256(f"numpy {np.__version__} scipy {scipy.__version__}".encode())
    for name in _CODE:
        path = _ROOT / name
        for file in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(file.relative_to(_ROOT).as_posix().encode())
            digest.update(file.read_bytes())
    digest.update(_plan_code().encode())
    return digest.hexdigest()


def plan_path(planned_leg, task: str) -> Path:
    """The cache file of the plan for this (planned) leg and task."""
    # the leg's parameters, not the file it came from: a moved or second checkout reads the same plans
    leg = dataclasses.replace(planned_leg, source="")
    key = hashlib.sha256(f"{leg!r}|{task}|{code_version()}".encode()).hexdigest()
    return cache_dir() / f"{key}.npz"


def load(planned_leg, task: str) -> tuple[np.ndarray, ...] | None:
    """(t_s, pw_q_us, pw_h_us, range_us) from the cache, or None when absent or unreadable."""
    path = plan_path(planned_leg, task)
    try:
        with np.load(path) as data:
            return tuple(np.array(data[k]) for k in ("t_s", "pw_q_us", "pw_h_us", "range_us"))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):  # absent, or cut short: plan again
        return None


def store(planned_leg, task: str, t_s, pw_q_us, pw_h_us, range_us) -> None:
    """Write a plan into the cache (atomically); a cache that cannot be written is skipped, not an error."""
    path = plan_path(planned_leg, task)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, t_s=t_s, pw_q_us=pw_q_us, pw_h_us=pw_h_us, range_us=range_us)
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)  # a full disk leaves no half-written plan behind
        print(f"note: plan cache {path.parent} not written ({exc.strerror or exc})", file=sys.stderr)


def grid_fcms_n(leg, lo_n: float, hi_n: float) -> list[float]:
    """The planned Fcm (``agents.residual.planned_fcm_n``) of every quadriceps Fcm in [lo_n, hi_n]."""
    from agents.residual import fcm_grid_index, grid_fcm_n

    return [grid_fcm_n(leg, k) for k in range(fcm_grid_index(leg, lo_n), fcm_grid_index(leg, hi_n) + 1)]


def training_grid(randomize: str = "first") -> list:
    """The planned legs a ``--randomize`` training run can meet (the env's Fcm range, SPEC §3)."""
    from fes_gym.envs.knee_fes import RANDOMIZE_FCM_MARGIN
    from fes_gym.subjects import SUBJECTS, load_subject

    legs = []
    for name in SUBJECTS:
        leg = load_subject(name)
        ends = (leg.fcm_first_n,) if randomize == "first" else (leg.fcm_first_n, leg.fcm_updated_n)
        lo, hi = (1.0 - RANDOMIZE_FCM_MARGIN) * min(ends), (1.0 + RANDOMIZE_FCM_MARGIN) * max(ends)
        legs += [leg.with_fcm(f) for f in grid_fcms_n(leg, lo, hi)]
    return legs


def _fill(job: tuple) -> str:
    from agents.residual import plan

    planned, task = job
    plan(planned, task)
    return f"{planned.name} Fcm {planned.quadriceps.fcm_n:.1f} N"


def bench_resets(n_resets: int, task: str = "repetitive", randomize: str = "first") -> float:
    """Resets per second of the residual agent's randomised training env (train.py's for ``task``), each reset
    a new draw of leg and Fcm, in a process that has planned nothing yet: the plans come from this cache or are
    synthesised (and stored). One reset before the clock starts loads the compiled kernels."""
    import time

    import gymnasium as gym

    from agents import residual
    from fes_gym import ENV_ID

    muscles = "quadriceps" if task == "repetitive" else "both"  # train.py's default
    env = residual.ResidualOnFeedforward(gym.make(ENV_ID, task=task, fatigue=True, muscles=muscles,
                                                  randomize={"fcm_around": randomize}))
    env.reset(seed=10**6)
    residual._PLANS.clear()
    start = time.perf_counter()
    for seed in range(n_resets):
        env.reset(seed=seed)
    return n_resets / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    import time
    from concurrent.futures import ProcessPoolExecutor

    from agents.residual import STRATEGY_OF_TASK
    from fes_gym.cli.common import ArgumentParser, int_in, run

    def body(args_list):
        p = ArgumentParser(prog="python -m agents.plans", description="fill the residual agent's plan cache")
        p.add_argument("--task", default="repetitive", choices=list(STRATEGY_OF_TASK))
        p.add_argument("--randomize", default="first", choices=("both", "first"))
        p.add_argument("--workers", type=int_in(1, 64), default=1)
        p.add_argument("--bench", type=int_in(1), default=None, metavar="N",
                       help="time N resets of the residual training env instead (plans from the cache or synthesised)")
        args = p.parse_args(args_list)
        if args.bench:
            rate = bench_resets(args.bench, args.task, args.randomize)
            print(f"{args.bench} resets of the residual training env: {rate:.3g} resets/s (plan cache {cache_dir()})")
            return 0
        jobs = [(leg, args.task) for leg in training_grid(args.randomize) if load(leg, args.task) is None]
        print(f"{len(jobs)} plans to synthesise into {cache_dir()}")
        start = time.perf_counter()
        with ProcessPoolExecutor(args.workers) as pool:
            for i, done in enumerate(pool.map(_fill, jobs), 1):
                print(f"{i}/{len(jobs)} {done} ({time.perf_counter() - start:.0f} s)", flush=True)
        return 0

    return run(body, argv, prog="python -m agents.plans")


if __name__ == "__main__":
    sys.exit(main())
