"""Sweeps of train.py's training (seeds x algorithms x tasks x hyperparameters) as Ray Tune trials.

A sweep file (YAML)::

    seeds: [0, 1, 2, 3, 4]
    algorithms: [ppo, sac]
    tasks: [repetitive]
    hyperparameters:        # a grid: each key (train.py --hyperparams) takes a list of values
      gamma: [0.95, 0.98]
    train:                  # train.py's options for every trial, by long name without "--"
      timesteps: 100000
      fatigue: true

Each trial is one ``python train.py ...`` process (started by the trial's Ray worker) writing
``<out>/models/<name>.zip``, ``.json`` and ``_progress.csv`` as train.py writes them (TensorBoard logs under
``<out>/tb``); ``<out>/trials.json`` lists every trial with its status (done, or failed with the error). Ray is
imported only inside the functions that run the sweep (the optional extra ``pip install .[cluster]``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
from argparse import Namespace
from collections.abc import Callable
from pathlib import Path

from fes_gym.cli.common import load_yaml, options_argv

SWEEP_KEYS = ("seeds", "algorithms", "tasks", "hyperparameters", "train")
NOT_SETTABLE = ("algo", "task", "seed", "hyperparams", "out_dir", "tb_dir", "name")  # the sweep sets these
TRIALS_FILE = "trials.json"
RAY_MISSING = "sweeps need Ray Tune: pip install 'ray[tune]>=2.9' (or pip install .[cluster])"


def read_sweep(path: Path) -> dict:
    """The sweep file's keys, checked (a ValueError names the file, the key and the value)."""
    import yaml

    try:
        spec = load_yaml(Path(path).read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}:" if mark else ""
        raise ValueError(f"{path}:{where} not valid YAML ({getattr(exc, 'problem', None) or exc})") from None
    if not isinstance(spec, dict):
        raise ValueError(f"{path}: expected a mapping with keys {', '.join(SWEEP_KEYS)}")
    unknown = set(spec) - set(SWEEP_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; allowed: {', '.join(SWEEP_KEYS)}")
    for key in ("seeds", "algorithms", "tasks"):
        if not isinstance(spec.get(key), list) or not spec[key]:
            raise ValueError(f"{path}: '{key}' must be a non-empty list, got {spec.get(key)!r}")
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in spec["seeds"]):
        raise ValueError(f"{path}: 'seeds' must be integers, got {spec['seeds']!r}")
    for key in ("hyperparameters", "train"):
        if not isinstance(spec.setdefault(key, {}) or {}, dict):
            raise ValueError(f"{path}: '{key}' must be a mapping, got {spec[key]!r}")
        spec[key] = spec[key] or {}
    for key, values in spec["hyperparameters"].items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{path}: hyperparameters.{key} must be a non-empty list of values, got {values!r}")
    fixed = {str(k).replace("-", "_") for k in spec["train"]} & set(NOT_SETTABLE)  # out-dir and out_dir alike
    if fixed:
        raise ValueError(f"{path}: train.{sorted(fixed)[0]} is set by the sweep itself")
    return spec


def train_options(train: dict) -> dict:
    """A sweep's ``train`` section by train.py's long option names (``n_envs`` -> ``n-envs``)."""
    return {str(key).replace("_", "-"): value for key, value in train.items()}


def _tag(value) -> str:
    return "".join(c if c.isalnum() or c in ".-" else "-" for c in str(value))


def trials(spec: dict, out: Path) -> list[dict]:
    """One entry per trial: ``name`` (the model's file stem) and ``argv`` (its train.py command line)."""
    grid_keys = list(spec["hyperparameters"])
    varying = [k for k in grid_keys if len(spec["hyperparameters"][k]) > 1]
    out_args = ["--out-dir", str(out / "models"), "--tb-dir", str(out / "tb")]
    train_argv = options_argv(train_options(spec["train"]), "train")
    result = []
    for algo, task, values, seed in itertools.product(spec["algorithms"], spec["tasks"],
                                                      itertools.product(*spec["hyperparameters"].values()),
                                                      spec["seeds"]):
        chosen = dict(zip(grid_keys, values))
        name = "_".join([str(algo), str(task), *(f"{k}{_tag(chosen[k])}" for k in varying), f"seed{seed}"])
        hyper = ["--hyperparams", *(f"{k}:{json.dumps(v)}" for k, v in chosen.items())] if chosen else []
        argv = ["--algo", str(algo), "--task", str(task), "--seed", str(seed), *train_argv, *hyper, *out_args,
                "--name", name]
        result.append({"name": name, "argv": argv})
    return result


def run_trial(config: dict, options: dict) -> None:
    """A Ray Tune function trainable: train.py's training of the trial ``config["trial"]`` (its parsed options in
    ``options``, by name), as its own ``python train.py ...`` process; reports the run's summary. In a process
    of its own the training runs as fast as train.py alone: inside the Ray worker, beside Ray's threads, it took
    ~20 % more CPU (results/sweeps/ppo_int_5seeds_timing.md)."""
    import subprocess
    import sys

    trial = config["trial"]
    trial_options: Namespace = options[trial["name"]]
    stem = Path(trial_options.out_dir) / trial["name"]
    command = "python train.py " + " ".join(trial["argv"])
    cfg = _finished_run(stem, command)
    if cfg is None:  # train.py writes the model, config and progress together when the trial completed
        root = Path(__file__).resolve().parents[2]  # this checkout, or the cluster worker's copy of it
        proc = subprocess.run([sys.executable, str(root / "train.py"), *trial["argv"]], cwd=root,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              preexec_fn=die_with_parent())
        cfg = _finished_run(stem, command)
        if proc.returncode != 0 or cfg is None:
            last = (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
            raise RuntimeError(last.removeprefix("train.py: error: "))
    best = _best_eval_return(stem.parent / f"{trial['name']}_progress.csv")
    _report({"timesteps_done": cfg["timesteps_done"], "wall_time_s": cfg["wall_time_s"],
             "best_eval_return": best, "saved": cfg["saved"]})


def die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` for a trial's process, or None off Linux: it has the kernel send the process SIGTERM when
    the thread that started it dies, so that a trial's train.py stops with a Ray worker that is killed (SIGKILL
    leaves the worker no chance to stop it); elsewhere the child runs to its end and saves a complete model. The C
    function is looked up here, in the parent: the forked child only calls it (no import between fork and exec)."""
    import ctypes
    import functools
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return None
    pr_set_pdeathsig = 1  # <linux/prctl.h>
    return functools.partial(ctypes.CDLL(None, use_errno=True).prctl, pr_set_pdeathsig, signal.SIGTERM)


def _finished_run(stem: Path, command: str) -> dict | None:
    """The config of a run of ``command`` already saved at ``stem`` (a sweep killed after the trial had saved its
    model but before Ray recorded it), else None."""
    config_path = stem.parent / f"{stem.name}.json"  # not with_suffix: a name may hold a dot (rate0.0003)
    if not (config_path.exists() and (stem.parent / f"{stem.name}.zip").exists()):
        return None
    try:  # train() writes the config last: a complete one means the run finished
        cfg = json.loads(config_path.read_text(encoding="utf-8"))
    except ValueError:
        return None
    return cfg if cfg.get("command") == command else None


def _report(metrics: dict) -> None:
    from ray import tune

    if hasattr(tune, "report"):
        tune.report(metrics)
    else:  # Ray < 2.39: the train session's report
        from ray import train

        train.report(metrics)


def _best_eval_return(progress_csv: Path) -> float:
    import csv

    if not progress_csv.exists():
        return math.nan
    with progress_csv.open(encoding="utf-8") as f:
        returns = [float(r["eval/mean_reward"]) for r in csv.DictReader(f) if r.get("eval/mean_reward")]
    return max(returns) if returns else math.nan


def _ray_modules():
    try:
        import ray
        from ray import tune
    except ImportError:
        raise RuntimeError(RAY_MISSING) from None
    return ray, tune


def _run_config(tune, storage: Path, verbose: int):
    from ray import train as ray_train

    run_config = getattr(tune, "RunConfig", None) or ray_train.RunConfig
    failure = getattr(tune, "FailureConfig", None) or ray_train.FailureConfig
    return run_config(name="tune", storage_path=str(storage), verbose=verbose,
                      failure_config=failure(max_failures=0, fail_fast=False))


def run_sweep(trial_list: list[dict], options: dict[str, Namespace], out: Path, *, address: str | None = None,
              cpus_per_trial: float = 1.0, max_concurrent: int | None = None, verbose: int = 1) -> list[dict]:
    """Run (or, where ``out`` holds a killed run of the same trials, resume) the trials on Ray Tune: a local
    Ray unless ``address`` names a cluster. Returns each trial's entry of ``trials.json``."""
    ray, tune = _ray_modules()
    root = Path(__file__).resolve().parents[2]
    # a trial's compiled kernels use the CPUs it reserved, not every core of the node
    env_vars = {"NUMBA_NUM_THREADS": str(max(1, int(cpus_per_trial)))}
    if address:  # the cluster's workers get this checkout, without the results and the virtual env
        runtime_env = {"working_dir": str(root), "excludes": ["results/", ".venv/", ".git/", "*.zip"],
                       "env_vars": env_vars}
    else:
        path = os.pathsep.join(filter(None, (str(root), os.environ.get("PYTHONPATH"))))
        runtime_env = {"env_vars": {**env_vars, "PYTHONPATH": path}}
    ray.init(address=address, runtime_env=runtime_env, include_dashboard=False, log_to_driver=verbose > 1,
             ignore_reinit_error=True)
    try:
        trainable = tune.with_resources(tune.with_parameters(run_trial, options=options), {"cpu": cpus_per_trial})
        storage = (out / "ray").resolve()
        if tune.Tuner.can_restore(storage / "tune"):
            tuner = tune.Tuner.restore(str(storage / "tune"), trainable, restart_errored=True)
        else:
            tuner = tune.Tuner(trainable, param_space={"trial": tune.grid_search(trial_list)},
                               tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent,
                                                           trial_name_creator=_trial_name,
                                                           trial_dirname_creator=_trial_name),
                               run_config=_run_config(tune, storage, verbose))
        grid = tuner.fit()
    finally:
        ray.shutdown()
    return _entries(trial_list, grid)


def _trial_name(trial) -> str:
    return trial.config["trial"]["name"]


def _entries(trial_list: list[dict], grid) -> list[dict]:
    by_name = {}
    for result in grid:
        name = (result.config or {}).get("trial", {}).get("name")
        if name is None:
            continue
        metrics = {k: result.metrics.get(k) for k in ("timesteps_done", "wall_time_s", "best_eval_return", "saved")
                   if result.metrics}
        error = None if result.error is None else str(result.error).strip().splitlines()[-1]
        by_name[name] = {"status": "failed" if error else "done", "error": error, **metrics}
    return [{"name": t["name"], "command": "python train.py " + " ".join(t["argv"]),
             **by_name.get(t["name"], {"status": "not run", "error": None})} for t in trial_list]


def write_trials(out: Path, sweep_file: Path, entries: list[dict], wall_s: float) -> Path:
    from fes_gym.cli.common import write_text_atomic

    doc = {"sweep_file": str(sweep_file), "wall_time_s": round(wall_s, 1), "cpu_count": os.cpu_count(),
           "trials": entries}
    return write_text_atomic(out / TRIALS_FILE, json.dumps(doc, indent=2) + "\n")


def _trials_doc(path: Path) -> dict:
    """A sweep's trials file as ``summary_markdown`` reads it, or ValueError naming the file and what is wrong."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        ok = (isinstance(doc, dict) and isinstance(doc.get("trials"), list) and {"sweep_file", "wall_time_s",
              "cpu_count"} <= set(doc) and all(isinstance(t, dict) and {"name", "status"} <= set(t)
                                                 for t in doc["trials"]))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not readable as a sweep's {TRIALS_FILE}: {exc}") from None
    if not ok:
        raise ValueError(f"{path}: not a sweep's {TRIALS_FILE} (sweep_file, wall_time_s, cpu_count and trials with "
                         "name and status)")
    return doc


def summary_markdown(sweep_dir: Path, read_models: Callable[[Path], tuple[dict, dict]]) -> str:
    """A sweep's trials and, per algorithm, task and hyperparameters, the best periodic-evaluation return over
    its seeds (mean, min, max): what ``evaluate.py --sweep`` prints. ``read_models``: lab.agents.evaluation's."""
    path = Path(sweep_dir) / TRIALS_FILE
    if not path.exists():
        raise ValueError(f"{sweep_dir}: no {TRIALS_FILE} (not a sweep.py output folder)")
    doc = _trials_doc(path)
    models, _ = read_models(Path(sweep_dir) / "models")
    lines = [f"# Sweep {doc['sweep_file']}", "", f"{len(doc['trials'])} trials, {doc['wall_time_s']} s wall "
             f"on {doc['cpu_count']} cores.", "", "| trial | status | env steps | wall s | best eval return |",
             "|---|---|---|---|---|"]
    groups: dict[str, list[float]] = {}
    for t in doc["trials"]:
        cfg = models.get(t["name"], {})
        best = cfg.get("best_eval", {}).get("return")
        lines.append(f"| {t['name']} | {t['status']}{': ' + t['error'] if t.get('error') else ''} | "
                     f"{cfg.get('timesteps_done', '')} | {cfg.get('wall_time_s', '')} | "
                     f"{'' if best is None else f'{best:.2f}'} |")
        if best is not None:
            groups.setdefault(t["name"].rsplit("_seed", 1)[0], []).append(best)
    lines += ["", "| algorithm, task, hyperparameters | seeds | best eval return: mean | min | max |",
              "|---|---|---|---|---|"]
    lines += [f"| {g} | {len(v)} | {sum(v) / len(v):.2f} | {min(v):.2f} | {max(v):.2f} |" for g, v in groups.items()]
    return "\n".join(lines) + "\n"
