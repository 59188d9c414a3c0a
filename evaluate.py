"""Compare the controllers of KneeFES-v0: open-loop oracle, MPC, PID, PPO, SAC and residual SAC.

    python evaluate.py [--train-missing] [--no-synthesize] [--out results] [--no-bench]
                       [--scenarios NAME ...] [--policies NAME ...] [--models DIR] [--patterns DIR]
    python evaluate.py --sweep DIR     (a sweep.py output folder: its trials and returns over seeds)

The comparison is ``lab.agents.evaluation`` (scenarios, policies, targets), its figures ``lab.agents.figures`` and
its markdown ``lab.agents.report``; this script parses the options and writes the files. The oracle replays
the committed pattern of ``results/synthesis/patterns/``; where none is committed (the unseen leg) it is
synthesised now (seconds; ``--no-synthesize`` reports it unavailable instead). A policy that is not
available (no committed model, no pattern, no MPC) is reported as such, with the reason. Writes
``<out>/evaluation.md``, ``<out>/evaluation.json`` and ``<out>/figures/eval_*.png``.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

from fes_gym.cli.common import ArgumentParser, Outputs, run, write_text_atomic

ROOT = Path(__file__).resolve().parent
RESULTS_DIR = ROOT / "results"


def parse_args(argv: list[str] | None = None):
    from lab.agents.evaluation import POLICIES, scenarios

    p = ArgumentParser(prog="evaluate.py", description=__doc__.split("\n")[0])
    p.add_argument("--train-missing", action="store_true",
                   help="where a model is missing, train a 2-minute one from the command in its JSON config")
    p.add_argument("--no-synthesize", dest="synthesize", action="store_false",
                   help="report the oracle unavailable where no pattern is committed (default: synthesise it now)")
    p.add_argument("--out", type=Path, default=RESULTS_DIR)
    p.add_argument("--no-bench", action="store_true", help="skip the environment throughput measurement")
    p.add_argument("--scenarios", nargs="+", default=None, choices=list(scenarios()), metavar="NAME",
                   help=f"run only these scenarios (default: all: {' '.join(scenarios())})")
    p.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES, metavar="NAME",
                   help=f"run only these policies (default: all: {' '.join(POLICIES)})")
    p.add_argument("--models", type=Path, default=RESULTS_DIR / "models", help="folder of the trained models")
    p.add_argument("--patterns", type=Path, default=RESULTS_DIR / "synthesis" / "patterns",
                   help="folder of the synthesised patterns the oracle replays")
    p.add_argument("--sweep", type=Path, default=None,
                   help="summarise this sweep.py output folder instead (writes <DIR>/sweep.md)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from lab.agents.evaluation import Sources

    args = parse_args(argv)
    if args.sweep is not None:
        return summarise_sweep(args.sweep)
    Sources(args.models, args.patterns).check(args.policies, ("--models", "--patterns"))  # before any work
    import torch

    torch.set_num_threads(1)  # one episode at a time: more threads only contend
    with Outputs() as outputs:
        outputs.folder(args.out, "--out")  # checked before the evaluation's minutes
        return _evaluate(args, argv, outputs)


def _evaluate(args, argv: list[str] | None, outputs: Outputs) -> int:
    from lab.agents.evaluation import Sources, run_evaluation
    from lab.agents.figures import draw_evaluation
    from lab.agents.report import evaluation_markdown

    train = None
    if args.train_missing:
        import train as train_script

        train = train_script.main
    sources = Sources(args.models, args.patterns, args.synthesize, train)
    command = "python evaluate.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv))
    evaluation = run_evaluation(command, sources, bench=not args.no_bench, only=args.scenarios,
                                policies=args.policies)
    _write(args.out, evaluation, outputs, lambda fig_dir: draw_evaluation(evaluation, fig_dir),
           evaluation_markdown(evaluation, args.out / "logs"))
    return 0


def summarise_sweep(sweep_dir: Path) -> int:
    from lab.agents.evaluation import read_models
    from lab.agents.sweep import summary_markdown

    text = summary_markdown(sweep_dir, read_models)
    print(text, end="")
    write_text_atomic(sweep_dir / "sweep.md", text)
    return 0


def _write(out: Path, evaluation, outputs: Outputs, draw, markdown: str) -> None:
    """The figures drawn in a scratch folder inside ``out``, then every file through ``outputs``."""
    with tempfile.TemporaryDirectory(prefix=".evaluation.", dir=out) as scratch:
        (Path(scratch) / "figures").mkdir()
        draw(Path(scratch) / "figures")
        (Path(scratch) / "evaluation.json").write_text(json.dumps(evaluation.as_json(), indent=2) + "\n",
                                                       encoding="utf-8")
        (Path(scratch) / "evaluation.md").write_text(markdown, encoding="utf-8")
        outputs.adopt(Path(scratch), out)
    print(f"wrote {out / 'evaluation.md'}, {out / 'evaluation.json'} and {out / 'figures'}{os.sep}eval_*.png")


if __name__ == "__main__":
    sys.exit(run(main, prog="evaluate.py"))
