"""Train an SB3 agent (SAC, PPO, TQC or CrossQ) on KneeFES-v0.

    python train.py --algo sac [--subject S6L] [--task track] [--fatigue] [--timesteps N] [--seed S] [--n-envs K]
                    [--env-wrapper agents.residual.ResidualOnFeedforward] [--hyperparams gamma:0.95 ...]

The env keywords are the hyperparameter block's ``env_kwargs`` (e.g. the training reward's ``w_co``)
overridden by the options. Saves ``<name>.zip`` (``<algo>_<task>_<subject>`` by default; the best model of
this run's periodic evaluations) with ``<name>.json`` (the command, hyperparameters, wall time, machine)
and ``<name>_progress.csv`` into a fresh run folder ``results/runs/<name>_<UTC time>/``, or into
``--out-dir``, where an existing ``<name>.zip`` is replaced only with ``--replace`` (the committed models
of ``results/models/`` are never overwritten by accident). TensorBoard logs and checkpoints go to a fresh
folder under ``results/tb/`` (not committed). The work is ``agents.training.train``; this script parses
and checks the options, and writes the files only when training completed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from fes_gym.cli.common import (
    ArgumentParser,
    Outputs,
    UsageError,
    add_leg_options,
    finite_float,
    int_in,
    load_yaml,
    options_argv,
    run,
)
from fes_gym.model.limits import WEIGHT_RANGE

ROOT = Path(__file__).resolve().parent
RUNS_DIR = ROOT / "results" / "runs"
TB_DIR = ROOT / "results" / "tb"


def add_sac_options(p: ArgumentParser) -> None:
    """SAC's (and TQC's, CrossQ's) entropy and actor-averaging options."""
    p.add_argument("--target-entropy", type=finite_float(), default=None,
                   help="SAC: entropy target of the automatic entropy coefficient (default: the block's, else -dim(A))")
    p.add_argument("--target-entropy-final", type=finite_float(), default=None,
                   help="SAC: move the entropy target linearly from its start value to this one over the run "
                        "(automatic entropy coefficient only)")
    p.add_argument("--average-actor-steps", type=int_in(1), default=None, metavar="N",
                   help="SAC: evaluate and save an exponential moving average of the actor's weights over N env "
                        "steps (Polyak averaging of the iterates) instead of the actor itself")
    p.add_argument("--ent-coef", type=finite_float(0.0, lo_open=True), default=None,
                   help="SAC: a fixed entropy coefficient instead of the block's (default 'auto')")


def make_parser() -> ArgumentParser:
    from agents.sb3 import ALGOS
    from fes_gym.envs.references import TASKS

    p = ArgumentParser(prog="train.py", description=__doc__.split("\n")[0])
    p.add_argument("--config", metavar="FILE.yml", help="the options of a config file (configs/): the committed models "
                   "are --config configs/ALGO.yml --seed K; options given here override the file's")
    p.add_argument("--algo", required=True, choices=list(ALGOS))
    add_leg_options(p)
    p.add_argument("--task", default="track", choices=TASKS)
    p.add_argument("--muscles", default=None, choices=("both", "quadriceps"),
                   help="default: quadriceps for repetitive (the reduced system), both otherwise")
    p.add_argument("--fatigue", action="store_true", help="train with the SPEC fatigue model on")
    p.add_argument("--randomize", nargs="?", const="both", default=None, choices=("both", "first"),
                   help="draw leg and Fcm at every episode: Fcm within 20 %% of the identified and validation-day "
                        "values (both, the default) or of the identified one (first)")
    p.add_argument("--randomize-subjects", nargs="+", default=None, metavar="LEG",
                   help="with --randomize: the legs drawn, uniformly over this list (a leg listed twice is drawn "
                        "twice as often; default the five legs once each)")
    p.add_argument("--w-co", type=finite_float(*WEIGHT_RANGE), default=None,
                   help="co-contraction weight of the training reward (default: env_kwargs of the hyperparameters)")
    add_sac_options(p)
    p.add_argument("--env-wrapper", default=None,
                   help="module.Class of a gymnasium.Wrapper (action or observation), or 'none' (default: the block's "
                        "env_wrapper)")
    p.add_argument("--residual-range-deg", type=finite_float(0.0, lo_open=True), default=None,
                   help="residual agent: static correction (deg) of action b = 1 (default: agents.residual."
                        "RESIDUAL_RANGE_DEG; only with --env-wrapper agents.residual.ResidualOnFeedforward)")
    p.add_argument("--residual-change-weight", type=finite_float(0.0), default=None,
                   help="residual agent: training-reward weight of the squared step-to-step change of its action "
                        "(default 0; only with --env-wrapper agents.residual.ResidualOnFeedforward)")
    p.add_argument("--hyperparams", nargs="+", default=[], metavar="KEY:VALUE",
                   help="override keys of the hyperparameter block, as rl-zoo3 does (e.g. gamma:0.95 "
                        "ent_coef:auto_0.005); values are read as YAML")
    p.add_argument("--timesteps", type=int_in(1), default=None, help="default: n_timesteps of agents/hyperparams.yaml")
    p.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0)
    p.add_argument("--n-envs", type=int_in(1, 256), default=None,
                   help="default: n_envs of the hyperparameters, else 1; more than 1 without an env wrapper or "
                        "--subproc: the native vector env (all envs stepped in one compiled call)")
    p.add_argument("--subproc", action="store_true",
                   help="SubprocVecEnv workers (default DummyVecEnv: one env step is ~40 us, IPC costs more)")
    p.add_argument("--max-minutes", type=finite_float(0.0, lo_open=True), default=None,
                   help="stop training after this wall time")
    p.add_argument("--eval-freq", type=int_in(1), default=5000, help="evaluate every N total env steps")
    p.add_argument("--threads", type=int_in(1, 256), default=1, help="torch threads (the machine is shared)")
    p.add_argument("--init-from", type=Path, default=None,
                   help="continue training this saved model (zip of the same algo; its JSON config is recorded, "
                        "and its <stem>_replay_buffer.pkl loaded if there is one)")
    p.add_argument("--save-replay-buffer", action="store_true",
                   help="SAC: also save the final replay buffer as <name>_replay_buffer.pkl, for --init-from")
    p.add_argument("--out-dir", type=Path, default=None,
                   help="folder for <name>.zip/.json/_progress.csv (default: a fresh results/runs/<name>_<time>/)")
    p.add_argument("--replace", action="store_true", help="replace an existing <name>.zip in --out-dir")
    p.add_argument("--tb-dir", type=Path, default=TB_DIR, help="TensorBoard logs and checkpoints")
    p.add_argument("--name", default=None, help="model file stem; default <algo>_<task>_<subject>")
    return p


def check_args(p: ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse bad values on one line (``p.error``: exit code 2), before any work."""
    from agents.sb3 import ENTROPY_ALGOS, RESIDUAL_WRAPPER
    from agents.wrappers import wrapper_class

    if args.env_wrapper not in (None, "none"):
        try:
            wrapper_class(args.env_wrapper)
        except (ImportError, AttributeError, ValueError) as exc:
            p.error(f"--env-wrapper: cannot use {args.env_wrapper!r} ({exc})")
    for name in ("residual_range_deg", "residual_change_weight"):
        if getattr(args, name) is not None and args.env_wrapper != RESIDUAL_WRAPPER:
            p.error(f"--{name.replace('_', '-')} needs --env-wrapper {RESIDUAL_WRAPPER}")
    if args.target_entropy_final is not None and args.ent_coef is not None:
        p.error("--target-entropy-final needs the automatic entropy coefficient, not --ent-coef")
    for name in ("target_entropy", "target_entropy_final", "ent_coef", "save_replay_buffer", "average_actor_steps"):
        if getattr(args, name) not in (None, False) and args.algo not in ENTROPY_ALGOS:
            p.error(f"--{name.replace('_', '-')} is an option of {', '.join(ENTROPY_ALGOS)}")
    if args.randomize_subjects is not None:
        from fes_gym.subjects import SUBJECTS

        if not args.randomize:
            p.error("--randomize-subjects needs --randomize")
        unknown = [name for name in args.randomize_subjects if name not in SUBJECTS]
        if unknown:
            p.error(f"--randomize-subjects: unknown leg {unknown[0]!r}; legs: {', '.join(SUBJECTS)}")
    if args.init_from is not None and not args.init_from.is_file():
        p.error(f"--init-from: no such model file {args.init_from}")


def config_argv(p: ArgumentParser, path: str) -> list[str]:
    """The options a config file stands for (``configs/*.yml``: train.py's long option names as keys, a list for
    an option of several values, true for a flag); a committed model is ``--config FILE --seed K``."""
    import yaml

    try:
        data = load_yaml(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        p.error(f"--config {path}: cannot read it ({' '.join(str(exc).split())[:200]})")
    if not isinstance(data, dict):
        p.error(f"--config {path}: not a mapping of train.py options")
    return options_argv(data, f"--config {path}", p, refused=("config", "help", "debug"))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """train.py's options, checked (a ``--config`` file's first, the command line's over them); adds
    ``overrides`` (the --hyperparams) and ``leg_name``."""
    from agents.training import check_block, check_rollout, parse_overrides
    from fes_gym.subjects import SubjectError, check_leg_name, load_subject

    p = make_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config")
    config, rest = pre.parse_known_args(argv)
    if config.config is not None:
        argv = config_argv(p, config.config) + rest
    args = p.parse_args(argv)
    if args.name and "{seed}" in args.name:
        args.name = args.name.replace("{seed}", str(args.seed))
    check_args(p, args)
    try:
        args.overrides = parse_overrides(args.algo, args.hyperparams)
    except ValueError as exc:
        p.error(f"--hyperparams: {exc}")
    try:  # the values too, here: a sweep checks every trial's options with this before Ray starts
        check_block(args.overrides)
    except ValueError as exc:
        raise UsageError(f"--hyperparams: {exc}") from None
    try:
        check_rollout(args)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        args.leg_name = load_subject(args.subject).name
    except SubjectError as exc:
        p.error(f"--subject: {exc}")
    if args.muscles is None:
        args.muscles = "quadriceps" if args.task == "repetitive" else "both"
    args.name = args.name or f"{args.algo}_{args.task}_{args.leg_name}"
    try:
        check_leg_name("--name", args.name)
    except SubjectError as exc:
        p.error(str(exc))
    return args


def _out_dir(args: argparse.Namespace, outputs: Outputs) -> Path:
    """``--out-dir`` (its ``<name>.zip`` replaced only with ``--replace``), else a fresh run folder."""
    if args.out_dir is None:
        RUNS_DIR.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        folder = RUNS_DIR / f"{args.name}_{stamp}"
        k = 1
        while folder.exists():
            k += 1
            folder = RUNS_DIR / f"{args.name}_{stamp}_{k}"
        return outputs.folder(folder, "--out-dir")
    model = args.out_dir / f"{args.name}.zip"
    if model.exists() and not args.replace:
        raise UsageError(f"--out-dir {args.out_dir}: {model} exists; pass --replace to replace it (or another "
                         "--name or --out-dir)")
    return outputs.folder(args.out_dir, "--out-dir")


def _main(argv: list[str] | None) -> int:
    args = parse_args(argv)
    from agents.training import replay_buffer_path, reserve_outputs, train

    command = "python train.py " + " ".join(sys.argv[1:] if argv is None else argv)
    buffer = replay_buffer_path(args.init_from) if args.init_from else None
    with Outputs(inputs=[args.init_from, buffer, args.subject if str(args.subject).endswith(".toml") else None]) \
            as outputs:
        out_dir = _out_dir(args, outputs)
        outputs.folder(args.tb_dir, "--tb-dir")
        config = train(args, command, reserve_outputs(outputs, out_dir, args.name, args.save_replay_buffer))
    print(f"saved {out_dir / (args.name + '.zip')} after {config['timesteps_done']} steps in "
          f"{config['wall_time_s'] / 60:.1f} min")
    return 0


def main(argv: list[str] | None = None) -> int:
    """train.py's command line; bad options and hyperparameters: one line on stderr, exit code 2."""
    return run(_main, argv, prog="train.py")


if __name__ == "__main__":
    sys.exit(main())
