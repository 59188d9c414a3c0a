"""Learning curves over training seeds: the periodic-evaluation return of each seed of a model stem against
env steps, read from the progress CSVs train.py writes beside each model (``<stem>_seed<K>_progress.csv``).

    python -m lab.agents.curves OUT.png STEM [STEM ...] [--models results/models [DIR ...]] [--best-by STEPS ...]

One panel per stem: every seed's curve and their median. A stem's seeds are looked for in each ``--models``
folder in turn (the first that has any); a stopped run's progress CSV counts without its model or JSON.
``--best-by 100000 200000`` also prints, per stem and seed, the best return reached by each step count;
``--legs-last 5`` the median of each leg's return over the last 5 evaluations, from SB3's ``evaluations.npz``
kept as ``<stem>_seed<K>_evaluations.npz``, a chain's last run only (one column per evaluation episode: with
``--randomize``, the five legs in ``fes_gym.subjects.SUBJECTS`` order); ``--between 300000 400000`` the median
over the evaluations in that window of env steps, whole return and per leg. A stem's return is the training reward's
over its periodic evaluation episodes (train.py's: with ``--randomize``, one episode on each of the five legs at
the nominal Fcm), so curves of stems trained on the same task and reward
compare directly.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from fes_gym.cli.common import ArgumentParser, Outputs, UsageError, int_in, run
from fes_gym.plotting import save_figure
from lab.agents.evaluation import read_progress

ROOT = Path(__file__).resolve().parents[2]  # the repository
DPI = 100


def seed_curves(models_dir: Path, stem: str) -> dict[int, tuple[list[int], list[float]]]:
    """seed -> (env steps, periodic-evaluation return) of the progress CSVs ``<stem>_seed<K>_progress.csv`` in
    ``models_dir`` that hold evaluations."""
    pattern = re.compile(rf"{re.escape(stem)}_seed(\d+)_progress\.csv")
    found = {int(m.group(1)): read_progress(path) for path in models_dir.glob(f"{stem}_seed*_progress.csv")
             if (m := pattern.fullmatch(path.name))}
    return {seed: curve for seed, curve in sorted(found.items()) if curve[0]}


def best_by(curves: dict[int, tuple[list[int], list[float]]], steps: list[int]) -> str:
    """Lines of a table: per seed, then the median over seeds, the best return reached by each step count
    ('-' where a seed had no evaluation by then, or stopped before it)."""
    def best(curve, n):
        reached = [r for s, r in zip(*curve) if s <= n]
        return max(reached) if reached and curve[0][-1] >= n else None

    rows = {f"seed {seed}": [best(curve, n) for n in steps] for seed, curve in curves.items()}
    rows["median"] = [None if None in col else float(np.median(col)) for col in zip(*rows.values())]
    return "\n".join(f"  {name:>8}  " + "  ".join("      -" if v is None else f"{v:7.1f}" for v in values)
                     for name, values in rows.items())


def median_curve(curves: dict[int, tuple[list[int], list[float]]]) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, median return over the seeds) over the steps every seed reached: at the first seed's
    evaluation steps, each seed's curve interpolated linearly (a chained run's evaluations, counted on from
    each seed's own earlier runs, fall on different steps)."""
    lo = max(min(steps) for steps, _ in curves.values())
    hi = min(max(steps) for steps, _ in curves.values())
    first_steps = np.array(next(iter(curves.values()))[0])
    grid = first_steps[(first_steps >= lo) & (first_steps <= hi)]
    at = [np.interp(grid, steps, returns) for steps, returns in curves.values()]
    return grid, np.median(at, axis=0)


def plot_seed_curves(by_stem: dict[str, dict], path: Path) -> Path:
    """One panel per stem: each seed's curve (thin) and the median over seeds (thick)."""
    from matplotlib.figure import Figure

    fig = Figure(layout="constrained", figsize=(6 * len(by_stem), 4.5))
    axes = np.atleast_1d(fig.subplots(1, len(by_stem), sharey=True))
    for ax, (stem, curves) in zip(axes, by_stem.items()):
        for seed, (steps, returns) in curves.items():
            ax.plot(steps, returns, lw=0.8, alpha=0.6, label=f"seed {seed}")
        ax.plot(*median_curve(curves), color="k", lw=2.0, label=f"median of {len(curves)} seeds")
        ax.set_yscale("symlog", linthresh=10.0)
        ax.set_xlabel("env steps (-)")
        ax.set_title(stem, fontsize=9)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("evaluation return (-)\nminus the training reward's cost, 5 legs")
    save_figure(fig, path, dpi=DPI)
    return path


def legs_last(models_dir: Path, stem: str, n_last: int) -> str:
    """Lines: per seed with an evaluations file, the median return of each evaluation episode (leg) over the last
    ``n_last`` evaluations."""
    from fes_gym.subjects import SUBJECTS

    lines = []
    for path in sorted(models_dir.glob(f"{stem}_seed*_evaluations.npz")):
        with np.load(path) as saved:
            results = saved["results"]
        legs = SUBJECTS if results.shape[1] == len(SUBJECTS) else [f"ep{k}" for k in range(results.shape[1])]
        medians = np.median(results[-n_last:], axis=0)
        lines.append(f"  {path.name.removesuffix('_evaluations.npz')} ({len(results)} evaluations): "
                     + "  ".join(f"{leg} {v:.1f}" for leg, v in zip(legs, medians)))
    return "\n".join(lines) or f"  no {stem}_seed<K>_evaluations.npz in {models_dir}"


def legs_between(models_dir: Path, stem: str, lo: int, hi: int) -> str:
    """Lines: per seed with an evaluations file, the median over its evaluations at env steps in (``lo``, ``hi``]
    of the whole return (the five legs' sum) and of each leg's, then (two seeds or more) the median of those over
    seeds: two stems trained on one trajectory (the same command and seed, another evaluated actor) compare
    evaluation for evaluation."""
    from fes_gym.subjects import SUBJECTS

    lines, per_seed = [], []
    for path in sorted(models_dir.glob(f"{stem}_seed*_evaluations.npz")):
        with np.load(path) as saved:
            steps, results = saved["timesteps"], saved["results"]
        chosen = results[(steps > lo) & (steps <= hi)]
        name = path.name.removesuffix("_evaluations.npz")
        if not len(chosen):
            lines.append(f"  {name}: no evaluation in ({lo:,}, {hi:,}]")
            continue
        legs = SUBJECTS if results.shape[1] == len(SUBJECTS) else [f"ep{k}" for k in range(results.shape[1])]
        per_seed.append([np.median(chosen.sum(axis=1)), *np.median(chosen, axis=0)])
        lines.append(f"  {name} ({len(chosen)} evaluations): " + _whole_and_legs(per_seed[-1], legs))
    if len(per_seed) > 1 and len({len(row) for row in per_seed}) == 1:
        lines.append(f"  median over {len(per_seed)} seeds: " + _whole_and_legs(np.median(per_seed, axis=0), legs))
    return "\n".join(lines) or f"  no {stem}_seed<K>_evaluations.npz in {models_dir}"


def _whole_and_legs(values, legs) -> str:
    return f"all {values[0]:.1f}  " + "  ".join(f"{leg} {v:.1f}" for leg, v in zip(legs, values[1:]))


def _main(argv: list[str] | None) -> int:
    p = ArgumentParser(prog="python -m lab.agents.curves", description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path, help="figure file (.png)")
    p.add_argument("stems", nargs="+", metavar="STEM", help="model stems, e.g. sac_repetitive_fatigue_random")
    p.add_argument("--models", type=Path, nargs="+", default=[ROOT / "results" / "models"], metavar="DIR",
                   help="folders of the trained models' progress CSVs, searched in turn")
    p.add_argument("--best-by", type=int_in(1), nargs="+", default=None, metavar="STEPS",
                   help="also print the best return each seed reached by these env step counts")
    p.add_argument("--legs-last", type=int_in(1), default=None, metavar="N",
                   help="also print each leg's median return over the last N evaluations "
                        "(<stem>_seed<K>_evaluations.npz)")
    p.add_argument("--between", type=int_in(0), nargs=2, default=None, metavar=("LO", "HI"),
                   help="also print the median return, whole and per leg, over the evaluations at env steps in "
                        "(LO, HI] (<stem>_seed<K>_evaluations.npz)")
    args = p.parse_args(argv)
    if args.between and args.between[0] >= args.between[1]:
        raise UsageError(f"--between: LO {args.between[0]} is not below HI {args.between[1]}")
    for folder in args.models:
        if not folder.is_dir():
            raise UsageError(f"--models: no such folder {folder}")
    by_stem = {stem: next((c for d in args.models if (c := seed_curves(d, stem))), {}) for stem in args.stems}
    missing = [stem for stem, curves in by_stem.items() if not curves]
    if missing:
        raise UsageError(f"--models {' '.join(map(str, args.models))}: no <stem>_seed<K>_progress.csv with "
                         f"evaluations for {', '.join(missing)}")
    for stem, curves in by_stem.items() if args.best_by else ():
        print(f"{stem}: best evaluation return by {', '.join(f'{n:,}' for n in args.best_by)} env steps")
        print(best_by(curves, args.best_by))
    for stem in args.stems if args.legs_last else ():
        folder = next(d for d in args.models if seed_curves(d, stem))
        print(f"{stem}: median return per leg over the last {args.legs_last} evaluations")
        print(legs_last(folder, stem, args.legs_last))
    for stem in args.stems if args.between else ():
        folder = next(d for d in args.models if seed_curves(d, stem))
        print(f"{stem}: median return over the evaluations in ({args.between[0]:,}, {args.between[1]:,}] env steps")
        print(legs_between(folder, stem, *args.between))
    with Outputs() as outputs:
        plot_seed_curves(by_stem, outputs.file(args.out, "OUT", suffixes=(".png",)))
    print(f"wrote {args.out} ({', '.join(f'{s}: {len(c)} seeds' for s, c in by_stem.items())})")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line; bad arguments: one line on stderr, exit code 2."""
    return run(_main, argv, prog="python -m lab.agents.curves")


if __name__ == "__main__":
    sys.exit(main())
