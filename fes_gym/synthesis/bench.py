"""Timings of the synthesis for ``fes_gym.bench``: strategy 1 with our gradients against a plain
``scipy.optimize`` run with default finite differences on the same problem, and one MPC re-plan."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numba
import numpy as np
from scipy.optimize import minimize

from fes_gym import criteria
from fes_gym.cli.common import ArgumentParser, run
from fes_gym.subjects import load_subject
from fes_gym.synthesis.mpc import MPCController, run_closed_loop
from fes_gym.synthesis.problem import PatternModel
from fes_gym.synthesis.strategies import (
    INIT_FRACTION,
    N_SAMPLES,
    START_DEG,
    T_END_S,
    TARGET_DEG,
    WEIGHTINGS,
    replay,
    strategy1,
    tracking_cost,
)


def plain_scipy_strategy1(subject: str = "S6L") -> dict:
    """Strategy 1 (weighting1) by ``minimize(method="L-BFGS-B")`` with scipy's default 2-point finite
    differences (step ~1.5e-8), on the same rollouts and cost as ours."""
    leg = load_subject(subject)
    model = PatternModel(leg, N_SAMPLES, T_END_S / N_SAMPLES)
    ref = criteria.quintic_reference(model.t_s, START_DEG, TARGET_DEG, T_END_S)

    def cost(z):
        return float(tracking_cost(model.evaluate(z, with_gradient=False).nominal, ref, WEIGHTINGS[1]))

    t0 = time.perf_counter()
    res = minimize(cost, np.full(model.n_vars, INIT_FRACTION), method="L-BFGS-B", bounds=[(0.0, 1.0)] * model.n_vars)
    elapsed = time.perf_counter() - t0
    theta = model.evaluate(res.x, with_gradient=False).nominal.theta_deg
    return {"solve_time_s": elapsed, "nfev": int(res.nfev), "iterations": int(res.nit), "success": bool(res.success),
            "message": str(res.message), "cost": float(res.fun), "nrmsd_pct": criteria.nrmsd(theta, ref)}


def bench_synthesis(threads: int = 1) -> dict:
    """Strategy 1 solve time (ours vs plain scipy, same run, ``threads`` numba threads) and MPC re-plan
    times on the S6L repetitive task with fatigue on. Times in s unless named ms."""
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        leg = load_subject("S6L")
        strategy1(leg, max_batches=2)  # compile / load the kernels outside the timing
        ours = strategy1(leg)
        plain = plain_scipy_strategy1()
        ref_fn = lambda t: criteria.repetitive_reference(t, criteria.repetitive_amplitude_deg("S6L"))  # noqa: E731
        ctrl = MPCController(leg, ref_fn)
        run_closed_loop(leg, ctrl.act, ref_fn, 6.0, fatigue=True)
        replan = np.asarray(ctrl.replan_ms[5:])  # skip the first calls (warm-up)
    finally:
        numba.set_num_threads(old)
    return {
        "threads": threads,
        "strategy1_solve_s": ours.solve_time_s,
        "strategy1_rollout_batches": ours.n_rollout_batches,
        "strategy1_nrmsd_pct": criteria.nrmsd(replay(leg, ours).theta_deg, ours.reference_deg),
        "plain_scipy_solve_s": plain["solve_time_s"],
        "plain_scipy_nfev": plain["nfev"],
        "plain_scipy_nrmsd_pct": plain["nrmsd_pct"],
        "plain_over_ours_time_ratio": plain["solve_time_s"] / ours.solve_time_s,
        "mpc_replan_ms_median": float(np.median(replan)),
        "mpc_replan_ms_p95": float(np.percentile(replan, 95)),
        "mpc_replan_ms_max": float(replan.max()),
    }


ONE_CORE_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


def bench_one_core() -> dict:
    """``bench_synthesis`` in a fresh process with every thread pool at 1 (BLAS included:
    see ``runtime``)."""
    done = subprocess.run([sys.executable, "-m", "fes_gym.synthesis.bench", "--json"], capture_output=True, text=True,
                          env={**os.environ, **ONE_CORE_ENV}, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"synthesis benchmark failed: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def section(quick: bool = False) -> dict:
    """The synthesis section of ``results/bench.md`` (``quick`` is accepted for the interface; the
    solves are the same, they are short)."""
    r = bench_one_core()
    return {"title": "Synthesis (S6L, one core: one process, BLAS and numba at 1 thread)", "rows": [
        (f"strategy 1 solve, ours ({r['strategy1_rollout_batches']} rollout batches, NRMSD "
         f"{r['strategy1_nrmsd_pct']:.2f} %)", f"{r['strategy1_solve_s']:.2f} s", "<= 2 s"),
        (f"strategy 1 solve, plain scipy L-BFGS-B default FD ({r['plain_scipy_nfev']} evaluations, NRMSD "
         f"{r['plain_scipy_nrmsd_pct']:.2f} %)", f"{r['plain_scipy_solve_s']:.2f} s", ""),
        ("plain scipy / ours, solve time", f"{r['plain_over_ours_time_ratio']:.1f} x", ""),
        ("MPC re-plan, median / p95 / max", f"{r['mpc_replan_ms_median']:.1f} / {r['mpc_replan_ms_p95']:.1f} / "
         f"{r['mpc_replan_ms_max']:.1f} ms", "<= 25 ms"),
    ]}


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="python -m fes_gym.synthesis.bench",
                        description="Strategy 1 solve time (ours and plain scipy) and MPC re-plan times on S6L")
    ap.add_argument("--json", action="store_true", help="one JSON line (what fes_gym.bench reads)")
    args = ap.parse_args(argv)
    result = bench_synthesis()
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(run(main, prog="python -m fes_gym.synthesis.bench"))
