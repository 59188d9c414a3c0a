"""Learning curves over training seeds: the periodic-evaluation return of each seed of a model stem against
env steps, read from the progress CSVs train.py writes beside each model (``<stem>_seed<K>_progress.csv``).

    python -m agents.curves OUT.png STEM [STEM ...] [--models results/models]

One panel per stem: every seed's curve and their median. A stem's return is the training reward's over its
periodic evaluation episodes (train.py's: with ``--randomize``, one episode on each of the five legs at the
nominal Fcm), so curves of stems trained on the same task and reward compare directly.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from agents.evaluation import read_models
from fes_gym.cli import ArgumentParser, Outputs, UsageError, run

ROOT = Path(__file__).resolve().parent.parent
DPI = 100


def seed_curves(models_dir: Path, stem: str) -> dict[int, tuple[list[int], list[float]]]:
    """seed -> (env steps, periodic-evaluation return) of the models ``<stem>_seed<K>`` in ``models_dir``."""
    _, curves = read_models(models_dir)
    pattern = re.compile(rf"{re.escape(stem)}_seed(\d+)")
    return {int(m.group(1)): curve for name, curve in sorted(curves.items()) if (m := pattern.fullmatch(name))}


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
    fig.savefig(path, dpi=DPI)
    return path


def _main(argv: list[str] | None) -> int:
    p = ArgumentParser(prog="python -m agents.curves", description=__doc__.split("\n")[0])
    p.add_argument("out", type=Path, help="figure file (.png)")
    p.add_argument("stems", nargs="+", metavar="STEM", help="model stems, e.g. sac_repetitive_fatigue_random")
    p.add_argument("--models", type=Path, default=ROOT / "results" / "models", help="folder of the trained models")
    args = p.parse_args(argv)
    if not args.models.is_dir():
        raise UsageError(f"--models: no such folder {args.models}")
    by_stem = {stem: seed_curves(args.models, stem) for stem in args.stems}
    missing = [stem for stem, curves in by_stem.items() if not curves]
    if missing:
        raise UsageError(f"--models {args.models}: no <stem>_seed<K>_progress.csv with evaluations for "
                         f"{', '.join(missing)}")
    with Outputs() as outputs:
        plot_seed_curves(by_stem, outputs.file(args.out, "OUT", suffixes=(".png",)))
    print(f"wrote {args.out} ({', '.join(f'{s}: {len(c)} seeds' for s, c in by_stem.items())})")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line; bad arguments: one line on stderr, exit code 2."""
    return run(_main, argv, prog="python -m agents.curves")


if __name__ == "__main__":
    sys.exit(main())
