"""``python -m fes_gym.bench``: time our code against a baseline in the same run; writes results/bench.md.

Every figure is a ratio or a throughput measured here, on this machine, in this run. The machine's
core count and load average are printed beside them, since other processes slow both sides.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

from fes_gym.cli.common import ArgumentParser, run
from fes_gym.diagnose.bench import section as diagnose_section
from fes_gym.envs.bench import section as env_section
from fes_gym.envs.bench import vector_section
from fes_gym.model.muscles import with_muscle_model
from fes_gym.simulator import Stepper, simulate, simulate_batch
from fes_gym.subjects import load_subject
from fes_gym.synthesis.bench import section as synthesis_section


def bench_protocol(duration_s: float, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pulse trains at random PW for both muscles, blocks of 0.5-2 s, sampled at 100 Hz."""
    rng = np.random.default_rng(seed)
    t = np.round(np.arange(0.0, duration_s + 0.005, 0.01), 10)
    out = []
    for scale in (420.0, 250.0):
        edges = np.cumsum(rng.uniform(0.5, 2.0, int(duration_s) + 2))
        levels = np.round(rng.uniform(0, scale, edges.size + 1) * (rng.uniform(size=edges.size + 1) > 0.3))
        out.append(levels[np.searchsorted(edges, t)])
    return t, out[0], out[1]


def _best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _step_time(leg, n_steps: int) -> float:
    """Best wall time (s) of n_steps random 50 ms control steps of the step API on the leg."""
    stepper = Stepper(leg, control_dt_s=0.05)
    commands = np.round(np.random.default_rng(3).uniform(0, 420, (n_steps, 2)))
    stepper.step(0.0, 0.0)  # compiles (or loads the cache) before timing

    def steps():
        stepper.reset()
        for q, h in commands:
            stepper.step(q, h)

    return _best_time(steps, 2)


def bench_simulator(duration_s: float = 60.0, n_steps: int = 20_000, batch: int = 256) -> dict:
    leg = load_subject("S6L")
    t, pw_q, pw_h = bench_protocol(duration_s)
    fast = simulate(leg, t, pw_q, pw_h)  # compiles (or loads the cache) before timing
    wall_fast = _best_time(lambda: simulate(leg, t, pw_q, pw_h), 5)
    t0 = time.perf_counter()
    ref = simulate(leg, t, pw_q, pw_h, method="reference")
    wall_ref = time.perf_counter() - t0
    diff_deg = float(np.abs(fast.theta_deg - ref.theta_deg).max())

    wall_steps = _step_time(leg, n_steps)

    n_pulses = int(round(duration_s * leg.frequency_hz))
    pq = np.round(np.random.default_rng(5).uniform(0, 420, (batch, n_pulses)))
    ph = np.round(np.random.default_rng(6).uniform(0, 250, (batch, n_pulses)))
    threads = numba.get_num_threads()
    simulate_batch(leg, duration_s, pq[:2], ph[:2])
    numba.set_num_threads(1)
    wall_batch1 = _best_time(lambda: simulate_batch(leg, duration_s, pq, ph), 2)
    numba.set_num_threads(threads)
    wall_batch = _best_time(lambda: simulate_batch(leg, duration_s, pq, ph), 2)
    control_steps = batch * duration_s / 0.05
    step_rate = n_steps / wall_steps
    batch1_rate = control_steps / wall_batch1
    return {
        "title": f"Simulator: the same {duration_s:g} s protocol on S6L (random pulse trains, both muscles)",
        "rows": [
            ("fast path (compiled RK4), simulated s per wall s", f"{duration_s / wall_fast:,.0f}",
             "thousands x real time"),
            ("reference path (LSODA rtol 1e-7, piecewise), simulated s per wall s", f"{duration_s / wall_ref:,.1f}",
             "baseline"),
            ("speed ratio fast / reference", f"{wall_ref / wall_fast:,.0f} x", ">= 200 x"),
            ("largest angle difference fast vs reference (deg)", f"{diff_deg:.5f}", "<= 0.05"),
            ("step API: 50 ms control steps per s (one leg, one core)", f"{step_rate:,.0f}", ">= 20,000"),
            (f"batch API: 50 ms steps per s, one core ({batch} rows)", f"{batch1_rate:,.0f}",
             ">= 200,000 (10 x 20,000)"),
            ("batch / step API throughput per core", f"{batch1_rate / step_rate:.1f} x", ""),
            (f"batch API: 50 ms steps per s, {threads} threads", f"{control_steps / wall_batch:,.0f}", ""),
        ],
    }


def bench_muscles(duration_s: float = 60.0, n_steps: int = 20_000) -> dict:
    """Ding's muscle model against the paper's on the same protocol and leg (``fes_gym.model.muscles``)."""
    huxley = load_subject("S6L")
    ding = with_muscle_model(huxley, "ding")
    t, pw_q, pw_h = bench_protocol(duration_s)
    for leg in (huxley, ding):
        simulate(leg, t[:50], pw_q[:50], pw_h[:50])  # compiles (or loads the cache) before timing
    wall = {leg.muscle_model is None: _best_time(lambda leg=leg: simulate(leg, t, pw_q, pw_h), 5)
            for leg in (huxley, ding)}
    fast = simulate(ding, t, pw_q, pw_h)
    t0 = time.perf_counter()
    ref = simulate(ding, t, pw_q, pw_h, method="reference")
    wall_ref = time.perf_counter() - t0
    wall_steps = _step_time(ding, n_steps)
    return {
        "title": f"Muscle models: Ding's and the paper's (Huxley) on the same {duration_s:g} s protocol on S6L",
        "rows": [
            ("Ding fast path (RK4 at tauc/4), simulated s per wall s", f"{duration_s / wall[False]:,.0f}", ""),
            ("Ding fast path time / Huxley fast path time", f"{wall[False] / wall[True]:.2f} x", ""),
            ("Ding speed ratio fast / reference (LSODA rtol 1e-7)", f"{wall_ref / wall[False]:,.0f} x", ""),
            ("Ding largest angle difference fast vs reference (deg)",
             f"{float(np.abs(fast.theta_deg - ref.theta_deg).max()):.5f}", "<= 0.05"),
            ("Ding step API: 50 ms control steps per s (one leg, one core)", f"{n_steps / wall_steps:,.0f}", ""),
        ],
    }


def render(sections: list[dict], command: str) -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        "# Benchmark",
        "",
        f"Made by `{command}` on {platform.platform()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores, load average {load:.2f} at the start. "
        "Each ratio compares two timings taken in the same run.",
        "",
    ]
    for sec in sections:
        lines += [f"## {sec['title']}", "", "| measure | value | target |", "|---|---|---|"]
        lines += [f"| {a} | {b} | {c} |" for a, b, c in sec["rows"]]
        lines.append("")
    return "\n".join(lines)


SECTIONS = {  # name -> section(quick) -> {"title": str, "rows": [(measure, value, target), ...]}
    "simulator": lambda quick: bench_simulator(duration_s=5.0, n_steps=500, batch=8) if quick else bench_simulator(),
    "muscles": lambda quick: bench_muscles(duration_s=5.0, n_steps=500) if quick else bench_muscles(),
    "synthesis": synthesis_section, "env": env_section, "vector": vector_section, "diagnosis": diagnose_section,
}


def main(argv=None) -> int:
    parser = ArgumentParser(prog="python -m fes_gym.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke check, not the benchmark)")
    parser.add_argument("--only", nargs="+", choices=list(SECTIONS), metavar="SECTION",
                        help=f"run only these sections (default: all: {' '.join(SECTIONS)})")
    parser.add_argument("--out", default="results/bench.md", help="markdown report (default results/bench.md)")
    args = parser.parse_args(argv)
    names = args.only or list(SECTIONS)
    sections = [SECTIONS[name](args.quick) for name in SECTIONS if name in names]
    command = ("python -m fes_gym.bench" + (" --quick" if args.quick else "")
               + (f" --only {' '.join(args.only)}" if args.only else "")
               + (f" --out {args.out}" if args.out != "results/bench.md" else ""))
    text = render(sections, command)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(text + "\n")
    tmp.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(run(main, prog="python -m fes_gym.bench"))
