"""Times a sweep against its single runs: issue 13's target, a sweep in <= 1.2 x its slowest single run per core.

    python -m lab.agents.sweep_timing SWEEP.yaml [--work DIR] [--out results/sweeps/<stem>_timing.md]

1. Every trial alone: its ``python train.py ...`` command as a subprocess, wall clock from start to exit
   (imports included, as a user times it), as many at once as there are cores (one core each).
2. The whole sweep: ``python sweep.py SWEEP.yaml`` (its default packing), wall clock from start to exit (Ray's
   start and shutdown included).

The ratio is the sweep's wall time over (the slowest single run x trials / cores used), cores used =
min(cores, trials): 1.0 is perfect sharing of the cores with no overhead. Needs Ray (``pip install .[cluster]``)
and an otherwise idle machine (the file records the load average before and after).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from fes_gym.cli.common import CommandFailed

ROOT = Path(__file__).resolve().parents[2]  # the repository


def _timed(argv: list[str]) -> float:
    """Wall seconds of one command run from the repository root (a failure raises, with its last line)."""
    start = time.perf_counter()
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise CommandFailed(f"{' '.join(argv[1:3])} ... exited {proc.returncode}: {last}")
    return time.perf_counter() - start


def single_runs(trial_list: list[dict], cores: int) -> dict[str, float]:
    """Each trial's train.py command alone (``cores`` at once): name -> wall seconds."""
    with ThreadPoolExecutor(cores) as pool:
        walls = pool.map(lambda t: _timed([sys.executable, "train.py", *t["argv"]]), trial_list)
        return dict(zip((t["name"] for t in trial_list), walls))


def report(sweep_file: Path, singles: dict[str, float], sweep_wall_s: float, cores: int, loads: tuple) -> str:
    """The markdown of the timing: each single run, the sweep, the ratio against the target."""
    used = min(cores, len(singles))
    slowest = max(singles.values())
    ideal = slowest * len(singles) / used
    ratio = sweep_wall_s / ideal
    lines = [f"# Sweep timing: {sweep_file}", "",
             f"`python -m lab.agents.sweep_timing {sweep_file}` on {cores} cores, load average "
             f"{loads[0]:.2f} before and {loads[1]:.2f} after.", "",
             "| single run (train.py alone, one core each) | wall s |", "|---|---|"]
    lines += [f"| {name} | {wall:.1f} |" for name, wall in singles.items()]
    lines += ["", f"- Slowest single run: {slowest:.1f} s; x {len(singles)} trials / {used} cores used = "
              f"{ideal:.1f} s.",
              f"- `python sweep.py {sweep_file}` (default packing), start to exit: {sweep_wall_s:.1f} s.",
              f"- Ratio: **{ratio:.2f}x** (target <= 1.2x: {'met' if ratio <= 1.2 else 'missed'})."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import tempfile

    from fes_gym.cli.common import ArgumentParser, run, write_text_atomic
    from lab.agents.sweep import read_sweep, trials

    def body(args_list):
        p = ArgumentParser(prog="python -m lab.agents.sweep_timing", description=__doc__.split("\n")[0])
        p.add_argument("sweep_file", type=Path)
        p.add_argument("--work", type=Path, default=None, help="the runs' outputs (default: a temporary folder)")
        p.add_argument("--out", type=Path, default=None, help="default results/sweeps/<stem>_timing.md")
        args = p.parse_args(args_list)
        work = args.work or Path(tempfile.mkdtemp(prefix="sweep_timing_"))
        trial_list = trials(read_sweep(args.sweep_file), work / "alone")
        (work / "alone" / "models").mkdir(parents=True, exist_ok=True)  # train.py writes into an existing folder
        cores = os.cpu_count() or 1
        load_before = os.getloadavg()[0]
        singles = single_runs(trial_list, cores)
        sweep_wall_s = _timed([sys.executable, "sweep.py", str(args.sweep_file), "--out", str(work / "sweep"),
                               "--verbose", "0"])
        text = report(args.sweep_file, singles, sweep_wall_s, cores, (load_before, os.getloadavg()[0]))
        out = args.out or ROOT / "results" / "sweeps" / f"{args.sweep_file.stem}_timing.md"
        write_text_atomic(out, text)
        print(text, end="")
        return 0

    return run(body, argv, prog="python -m lab.agents.sweep_timing")


if __name__ == "__main__":
    sys.exit(main())
