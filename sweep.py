"""Run a sweep of train.py trainings (seeds x algorithms x tasks x hyperparameters) as Ray Tune trials.

    python sweep.py SWEEP.yaml [--out DIR] [--address ray://HOST:10001] [--cpus-per-trial C] [--max-concurrent K]

The sweep file's format is ``lab.agents.sweep``'s docstring. A local Ray on this machine by default, an existing
cluster with ``--address``. Every trial's command line is checked by train.py's parser before Ray starts (a
bad one: one line, exit code 2). Each trial writes ``<out>/models/<name>.zip`` with its JSON config and
progress CSV as train.py does; ``<out>/trials.json`` lists the trials, done or failed (with the error). The
same command on the same ``--out`` resumes a killed sweep: finished trials are kept, the others rerun. A
failed trial does not stop the others; the exit code is then 1. ``python evaluate.py --sweep <out>``
summarises the output. On a local Ray with more trials than cores, every trial starts at once by default
(``--cpus-per-trial`` = cores / trials, at least ``MIN_CPUS_PER_TRIAL``): the operating system shares the cores
among them, so the sweep takes about trials / cores single runs, not a whole extra round for the last few
(5 trials on 2 cores: 2.5 runs' time, not 3). Needs the optional extra: ``pip install .[cluster]``. On a
cluster the trials write to ``--out`` on the node that runs them: give a folder every node sees (a shared file system).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from fes_gym.cli.common import ArgumentParser, Outputs, UsageError, finite_float, int_in, options_argv, run

ROOT = Path(__file__).resolve().parent
SWEEPS_DIR = ROOT / "results" / "sweeps"
PLAN_FILE = "sweep_plan.json"  # the trials of the sweep in this folder: a resume must be the same sweep
MIN_CPUS_PER_TRIAL = 0.25  # automatic packing: at most 4 trials share a core (each holds ~0.4 GB)


def parse_args(argv: list[str] | None):
    p = ArgumentParser(prog="sweep.py", description=__doc__.split("\n")[0])
    p.add_argument("sweep_file", type=Path, help="the sweep (YAML)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default results/sweeps/<file stem>)")
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start a local Ray)")
    p.add_argument("--cpus-per-trial", type=finite_float(0.0, lo_open=True), default=None,
                   help="CPUs Ray reserves per trial (default: 1 on a cluster; on a local Ray, cores / trials when "
                        f"trials outnumber cores, at least {MIN_CPUS_PER_TRIAL}, else 1)")
    p.add_argument("--max-concurrent", type=int_in(1), default=None,
                   help="most trials at once (default: as CPUs allow)")
    p.add_argument("--verbose", type=int, default=1, choices=(0, 1, 2), help="Ray Tune's verbosity (default 1)")
    return p.parse_args(argv)


def cpus_per_trial(n_trials: int, address: str | None, cpu_count: int | None = None) -> float:
    """The automatic ``--cpus-per-trial``: 1 on a cluster (its size is not known here); on a local Ray, the cores
    shared among all trials at once when they outnumber the cores (at least MIN_CPUS_PER_TRIAL), else 1."""
    import os

    cores = cpu_count or os.cpu_count() or 1
    if address or n_trials <= cores:
        return 1.0
    # rounded down to Ray's resource precision (1e-4), so that n_trials x the share never exceeds the cores
    return max(math.floor(cores / n_trials * 1e4) / 1e4, MIN_CPUS_PER_TRIAL)


def checked_options(trial_list: list[dict]) -> dict:
    """Each trial's train.py options, parsed as train.py parses them (a bad one is a usage error naming the trial)."""
    import contextlib
    import io

    import train

    options = {}
    for t in trial_list:
        if t["name"] in options:  # two trials would write one model
            raise UsageError(f"trial {t['name']}: listed twice (a seed, algorithm, task or value repeated)")
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                options[t["name"]] = train.parse_args(t["argv"])
        except SystemExit:
            message = err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else "bad options"
            raise UsageError(f"trial {t['name']}: {message.removeprefix('train.py: error: ')}") from None
        except UsageError as exc:  # a value train.py checks after parsing (--hyperparams)
            raise UsageError(f"trial {t['name']}: {exc}") from None
    return options


def check_train_section(options: dict, path: Path) -> None:
    """The sweep's ``train`` values, by train.py's option names, against its options (``timesteps: false`` would
    be left out unseen)."""
    import train

    parser = train.make_parser()
    parser.prog = "sweep.py"
    options_argv(options, f"{path}: train", parser)


def _plan(out: Path, trial_list: list[dict]) -> None:
    """Record the trials in ``out``, or check that a resumed folder holds the same ones."""
    from fes_gym.cli.common import write_text_atomic

    plan = out / PLAN_FILE
    if plan.exists() and json.loads(plan.read_text(encoding="utf-8")) != trial_list:
        raise UsageError(f"{out} holds another sweep's trials ({plan}); give another --out")
    write_text_atomic(plan, json.dumps(trial_list, indent=2) + "\n")


def _main(argv: list[str] | None) -> int:
    from lab.agents.sweep import read_sweep, run_sweep, train_options, trials, write_trials

    args = parse_args(argv)
    if not args.sweep_file.is_file():
        raise UsageError(f"no such sweep file {args.sweep_file}")
    out = (args.out or SWEEPS_DIR / args.sweep_file.stem).resolve()
    spec = read_sweep(args.sweep_file)
    check_train_section(train_options(spec["train"]), args.sweep_file)
    trial_list = trials(spec, out)
    options = checked_options(trial_list)
    Outputs().folder(out, "--out", parents=True)  # a file there, a read-only folder: one line naming --out
    _plan(out, trial_list)
    cpus = args.cpus_per_trial or cpus_per_trial(len(trial_list), args.address)
    start = time.perf_counter()
    try:
        entries = run_sweep(trial_list, options, out, address=args.address, cpus_per_trial=cpus,
                            max_concurrent=args.max_concurrent, verbose=args.verbose)
    except RuntimeError as exc:  # Ray missing, or no cluster at --address
        raise UsageError(str(exc)) from None
    path = write_trials(out, args.sweep_file, entries, time.perf_counter() - start)
    failed = [e for e in entries if e["status"] != "done"]
    for e in failed:
        print(f"sweep.py: trial {e['name']} {e['status']}: {e['error']}", file=sys.stderr)
    print(f"{len(entries) - len(failed)} of {len(entries)} trials done; wrote {path} and {out / 'models'}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    """sweep.py's command line; bad options or sweep files: one line on stderr, exit code 2."""
    return run(_main, argv, prog="sweep.py")


if __name__ == "__main__":
    sys.exit(main())
