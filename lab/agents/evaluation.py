"""The controller comparison of KneeFES-v0 that ``evaluate.py`` runs: scenarios, one rollout per policy and
scenario, and the targets judged as data.

``run_evaluation`` returns an ``Evaluation``; ``lab.agents.figures`` draws it and ``lab.agents.report`` writes it
as markdown. Scenarios: nominal ``track`` on S6L; ``repetitive`` with fatigue on each of the five legs
(quadriceps only, Fcm first-identified: the oracle was planned on that leg without fatigue); legs the
agents were not trained on (``track`` on S10R, ``repetitive`` with fatigue on the unseen leg file
``agents/legs/U1.toml``); sensor noise on the two legs where closed loop is hardest. Every policy runs
in the same environment, one deterministic episode each (20 noise draws in the noisy scenarios). A learned
controller is every training seed of its model found (``model_files``), each run on every episode (noisy
scenarios: the seeds share the 20 draws, ``episodes_per_model``); the
scenario entry holds every run's NRMSD and, against the oracle's, the IQM of the ratio with its 95 %
stratified-bootstrap interval (``lab.agents.aggregate``); ``aggregates`` pools the five legs (seeds x legs).
"""

from __future__ import annotations

import json
import math
import os
import shlex
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from agents.base import Policy, rollout
from agents.models import REPETITIVE_MODELS, model_files
from agents.oracle import OracleReplay
from agents.pid import PIDPolicy
from fes_gym import ENV_ID
from fes_gym.cli.common import input_folder
from fes_gym.io import ProtocolError, read_protocol
from fes_gym.subjects import SUBJECTS
from lab.agents import aggregate
from lab.findings import Finding

UNSEEN_LEG = Path(__file__).resolve().parents[2] / "agents" / "legs" / "U1.toml"
POLICIES = ("oracle", "MPC", "PID", "PPO", "SAC", "SAC-res", "PPO-int")
METRIC_KEYS = ("nrmsd_pct", "e_mus", "e_art_w", "mean_r_co", "max_pw_q_us", "max_pw_h_us", "return",
               "terminated", "n_clipped")
# the comparison's targets (README): SAC on the nominal track, closed loop under fatigue
SAC_TRACK_NRMSD_PCT = 5.0
SAC_TRACK_EMUS_RATIO = 1.5
CLOSED_LOOP_NRMSD_RATIO = 0.5
SAC_TRACK_MAX_MINUTES = 30.0
SCENARIO_SAC_TRACK = "sac_track_S6L"
# how each closed-loop policy is judged on each leg: "interval" (the 95 % interval of the ratio's IQM over
# training seeds wholly below the ratio) or "iqm" (the IQM at or below it, its interval stated)
JUDGED_CLOSED_LOOP = {"SAC": "iqm", "SAC-res": "interval", "PPO-int": "iqm", "MPC": "iqm"}
MIN_TRAINING_SEEDS = 5  # a learned controller's target is judged over at least this many training seeds
LEARNED = ("PPO", "SAC", "SAC-res", "PPO-int")
# model stems: <stem>_seed{K}.zip per training seed K (agents.models.model_files); REPETITIVE_MODELS (SAC-res,
# PPO-int: repetitive only) is agents.models'
TRACK_MODELS = {"SAC": "sac_track_S6L", "PPO": "ppo_track_S6L"}
# sensor-noise scenarios: the two legs where closed loop is hardest (S9L: most sensitive, S9R: weakest)
NOISY_LEGS = ("S9L", "S9R")
NOISE_DEG = 0.3  # s.d. of the measured angle (the seed's sensor: 0.2-0.5 deg)
NOISE_SEEDS = 20  # noisy episodes per controller: a learned one's training seeds share them (episodes_per_model)


class Unavailable(Exception):
    """A policy that cannot be run in a scenario; the message says why."""


@dataclass
class Evaluation:
    """What ``run_evaluation`` measured.

    command : the command line that produced it.
    scenarios : scenario name -> {"env_kwargs": ..., "policies": policy -> metrics or unavailability}.
    trajectories : scenario name -> policy -> the deterministic episode (seed 0) on the control grid.
    findings : the targets judged (``findings``).
    models : model stem -> its train.py config (with ``best_eval`` where a progress CSV gives it).
    curves : model stem -> (env steps, periodic-evaluation return).
    machine : CPU cores and torch threads of the run (measured).
    env_bench : the environment's throughput (``fes_gym.envs.bench.bench_env``), or None.
    wall_s : wall time of the whole comparison (s).
    aggregates : policy -> NRMSD ratio to the oracle pooled over the five legs' repetitive task with fatigue
        (``aggregate_over_legs``), or the reason it is not available.
    """

    command: str
    scenarios: dict
    trajectories: dict
    findings: list[Finding]
    models: dict
    curves: dict
    machine: dict
    env_bench: dict | None = None
    wall_s: float = 0.0
    aggregates: dict | None = None

    def as_json(self) -> dict:
        """evaluation.json: everything but the trajectories and curves (they are in the figures)."""
        return {"command": self.command, "scenarios": self.scenarios,
                "findings": [asdict(f) for f in self.findings], "models": self.models,
                "aggregates": self.aggregates or {}, "learning_curves": bool(self.curves), "machine": self.machine,
                **({"env_bench": self.env_bench} if self.env_bench else {}), "wall_s": self.wall_s}


def scenarios(unseen_leg: Path = UNSEEN_LEG) -> dict[str, dict]:
    """name -> {"env": env kwargs, "strategy": the oracle pattern's strategy, "models": policy -> model stem,
    "seeds": env seeds (noisy scenarios only)}."""
    track = {"task": "track", "muscles": "both", "fcm": "first"}
    rep = {"task": "repetitive", "muscles": "quadriceps", "fcm": "first", "fatigue": True}
    out = {"track_S6L": {"env": {**track, "subject": "S6L"}, "strategy": "strategy1", "models": TRACK_MODELS}}
    for leg in SUBJECTS:
        out[f"repetitive_fatigue_{leg}"] = {"env": {**rep, "subject": leg}, "strategy": "reduced",
                                            "models": REPETITIVE_MODELS}
    out["unseen_track_S10R"] = {"env": {**track, "subject": "S10R"}, "strategy": "strategy1", "models": TRACK_MODELS}
    out["unseen_repetitive_fatigue_U1"] = {"env": {**rep, "subject": str(unseen_leg)}, "strategy": "reduced",
                                           "models": REPETITIVE_MODELS}
    for leg in NOISY_LEGS:  # a real angle sensor: the closed-loop policies over several noise draws
        out[f"noisy_repetitive_fatigue_{leg}"] = {"env": {**rep, "subject": leg, "obs_noise_deg": NOISE_DEG},
                                                  "strategy": "reduced", "models": REPETITIVE_MODELS,
                                                  "seeds": list(range(NOISE_SEEDS))}
    return out


def find_pattern(patterns_dir: Path, subject: str, strategy: str, fcm: str) -> Path:
    """The synthesised pattern of (subject, strategy) planned on the ``fcm`` leg, found by its metadata."""
    if not patterns_dir.is_dir():
        raise Unavailable(f"no synthesised patterns ({patterns_dir} is missing)")
    for path in sorted(patterns_dir.glob("*.csv")):
        try:
            meta = read_protocol(path).metadata
        except ProtocolError:
            continue
        weighting_ok = strategy != "strategy1" or meta.get("weighting", "1") == "1"
        if (meta.get("subject") == subject and meta.get("strategy") == strategy
                and meta.get("fcm", "first") == fcm and weighting_ok):
            return path
    raise Unavailable(f"no {strategy} pattern for {subject} (fcm {fcm}) in {patterns_dir}")


def synthesize_pattern(env, strategy: str) -> OracleReplay:
    """Run the synthesis now for a leg that has no committed pattern."""
    try:
        from fes_gym.synthesis import SynthesisFailed
    except ImportError as exc:
        raise Unavailable(f"fes_gym.synthesis is not importable ({exc})") from None
    try:
        return OracleReplay.synthesised(env.unwrapped.leg, strategy)
    except SynthesisFailed as exc:
        raise Unavailable(str(exc)) from None


def make_mpc(env) -> Policy:
    """The synthesis package's MPC behind the policy interface (``agents.mpc.synthesis_mpc``): it plans with the
    env's nominal leg (fatigue, when on, is a model error it has to absorb) against the env's reference, on the
    env's control interval."""
    from agents.mpc import synthesis_mpc

    try:
        return synthesis_mpc()
    except ImportError as exc:
        raise Unavailable(f"no MPC controller (fes_gym.synthesis.mpc: {exc})") from None


def retraining_argv(config: dict, model_path: Path) -> list[str]:
    """train.py arguments of a short run (20,000 steps, 2 minutes) of the command recorded in a model's
    JSON config, writing ``model_path``: enough to run the comparison, not to meet a target."""
    recorded = shlex.split(config.get("command", ""))
    if recorded[:2] != ["python", "train.py"]:
        raise Unavailable(f"{model_path.with_suffix('.json')}: no train.py command recorded")
    argv, skip = [], False
    for word in recorded[2:]:  # a short run from scratch: no --init-from, nor its value
        if skip or word == "--init-from":
            skip = not skip
            continue
        argv.append(word)
    return argv + ["--timesteps", "20000", "--max-minutes", "2", "--name", model_path.stem,
                   "--out-dir", str(model_path.parent), "--tb-dir", str(model_path.parent / "tb")]


def load_agent(path: Path, env, train: Callable[[list[str]], object] | None = None) -> Policy:
    """The SB3 model at ``path`` for ``env``; where it is missing and ``train`` is given, ``train`` (train.py's
    main) runs a short version of the command in the JSON config beside it first."""
    from agents.sb3 import SB3Policy

    config_path = path.with_suffix(".json")
    if not path.exists() and train is not None and config_path.exists():
        train(retraining_argv(json.loads(config_path.read_text(encoding="utf-8")), path))
    if not path.exists():
        raise Unavailable(f"no committed model {path} (run train.py, or evaluate.py --train-missing)")
    agent = SB3Policy(path)
    try:
        agent.wrap(env)  # checks the spaces of the env it will act in
    except ValueError as exc:
        raise Unavailable(str(exc)) from None
    return agent


@dataclass(frozen=True)
class Sources:
    """Where the comparison finds what it replays: trained models, committed patterns, and what to do
    where they are missing (``synthesize``: plan the oracle now; ``train``: train.py's main, for a short
    model)."""

    models_dir: Path
    patterns_dir: Path
    synthesize: bool = True
    train: Callable[[list[str]], object] | None = None

    def check(self, policies: Iterable[str], names: tuple[str, str] = ("models_dir", "patterns_dir")) -> None:
        """The folders that ``policies`` read exist (``names``: how the caller calls them): a typo in one is an
        error, never a report of every policy unavailable."""
        policies = set(policies)
        if policies & set(LEARNED):
            input_folder(self.models_dir, names[0])
        if "oracle" in policies:
            input_folder(self.patterns_dir, names[1])


def _oracle(spec: dict, env, sources: Sources) -> Policy:
    try:
        pattern = find_pattern(sources.patterns_dir, env.unwrapped.leg.name, spec["strategy"], spec["env"]["fcm"])
    except Unavailable:
        if not sources.synthesize:
            raise
        return synthesize_pattern(env, spec["strategy"])
    return OracleReplay.from_protocol(pattern)


# the policies that are not trained models, by name: (scenario, env, sources) -> the policy
PLANNED_POLICIES = {"oracle": _oracle, "MPC": lambda spec, env, sources: make_mpc(env),
                    "PID": lambda spec, env, sources: PIDPolicy()}


def make_policies(policy_name: str, spec: dict, env, sources: Sources) -> list[tuple[int | None, Policy]]:
    """The policy ``policy_name`` for the scenario ``spec``: [(None, policy)], or for a learned controller
    [(training seed, policy)] of every model found (raises Unavailable, with the reason)."""
    if policy_name in PLANNED_POLICIES:
        return [(None, PLANNED_POLICIES[policy_name](spec, env, sources))]
    if policy_name not in spec["models"]:
        raise Unavailable(f"no {policy_name} model for this task (trained on repetitive only)")
    stem = spec["models"][policy_name]
    files = model_files(sources.models_dir, stem) or [(0, sources.models_dir / f"{stem}_seed0.zip")]
    return [(seed, load_agent(path, env, sources.train)) for seed, path in files]


def _plain(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    return round(float(v), 5)


def policy_entry(runs: list[list[tuple[dict, dict]]], model_seeds: list, policy: Policy, wall_s: float) -> dict:
    """The JSON entry of one policy in one scenario from its runs (per model, per episode seed): the first
    run's metrics; over several runs the NRMSD of each (``nrmsd_pct_seeds``, flat), its mean and s.d. and
    the largest PW of all; for learned controllers the training seeds, the NRMSD per seed and episode
    (``nrmsd_pct_runs``) and its IQM over all runs."""
    flat = [run for per_model in runs for run in per_model]
    metrics = flat[0][0]
    entry = {"available": True, **{k: _plain(metrics[k]) for k in METRIC_KEYS}}
    if len(flat) > 1:
        nrmsd = [m["nrmsd_pct"] for m, _ in flat]
        entry.update(nrmsd_pct_seeds=[_plain(v) for v in nrmsd], nrmsd_pct_mean=_plain(np.mean(nrmsd)),
                     nrmsd_pct_sd=_plain(np.std(nrmsd, ddof=1)),
                     max_pw_q_us=_plain(max(m["max_pw_q_us"] for m, _ in flat)),
                     max_pw_h_us=_plain(max(m["max_pw_h_us"] for m, _ in flat)))
    if model_seeds[0] is not None:
        entry.update(model_seeds=list(model_seeds),
                     nrmsd_pct_runs=[[_plain(m["nrmsd_pct"]) for m, _ in per_model] for per_model in runs],
                     nrmsd_pct_iqm=_plain(aggregate.iqm([m["nrmsd_pct"] for m, _ in flat])))
    entry["source"] = getattr(policy, "source", "") or getattr(policy, "config", {}).get("command", "")
    entry["wall_s"] = round(wall_s, 2)
    return entry


def ratio_runs(entry: dict, oracle: dict) -> np.ndarray:
    """NRMSD over the oracle's, per run (training seeds x episodes; one row for a policy without seeds)."""
    runs = entry.get("nrmsd_pct_runs") or [entry.get("nrmsd_pct_seeds", [entry["nrmsd_pct"]])]
    return np.asarray(runs, dtype=np.float64) / oracle.get("nrmsd_pct_mean", oracle["nrmsd_pct"])


def ratio_summary(entry: dict, oracle: dict) -> dict:
    """The ratio's IQM over all runs and its 95 % stratified-bootstrap interval (the runs of one scenario
    are one task), with the number of training seeds (1 for a policy without)."""
    value, lo, hi = aggregate.iqm_interval(ratio_runs(entry, oracle).reshape(-1))
    return {"ratio_iqm": _plain(value), "ratio_ci95": [_plain(lo), _plain(hi)],
            "training_seeds": len(entry.get("model_seeds", [None]))}


def episodes_per_model(env_seeds: list[int], n_models: int) -> list[int]:
    """The episode seeds each of ``n_models`` models runs: the first ceil(len / n_models) of ``env_seeds``, so that
    a controller gets at least len(env_seeds) episodes in all (20 noise draws: 4 for each of 5 training seeds, the
    same 4 for each: paired)."""
    return env_seeds[: max(1, math.ceil(len(env_seeds) / n_models))]


def run_scenario(name: str, spec: dict, sources: Sources, policies: Iterable[str] = POLICIES) -> tuple[dict, dict]:
    """Every policy on the scenario ``spec``: ({"env_kwargs", "policies"}, policy -> the first run's
    trajectory); every available policy's entry gets its ratio to the oracle (``ratio_summary``)."""
    env = gym.make(ENV_ID, **spec["env"])
    leg = env.unwrapped.leg
    results, trajectories = {}, {}
    for policy_name in policies:
        start = time.perf_counter()
        try:
            agents = make_policies(policy_name, spec, env, sources)
            episodes = episodes_per_model(spec.get("seeds", [0]), len(agents))
            runs = [[rollout(env, policy, seed=seed) for seed in episodes] for _, policy in agents]
        except Unavailable as exc:
            results[policy_name] = {"available": False, "reason": str(exc)}
            print(f"  {name:32s} {policy_name:7s} unavailable: {exc}")
            continue
        entry = results[policy_name] = policy_entry(runs, [k for k, _ in agents], agents[0][1],
                                                    time.perf_counter() - start)
        trajectories[policy_name] = runs[0][0][1]
        print(f"  {name:32s} {policy_name:7s} NRMSD {entry.get('nrmsd_pct_iqm', entry['nrmsd_pct']):6.2f} %  "
              f"({len(runs)} model(s) x {len(runs[0])} episode(s))  E_mus {entry['e_mus']:.3f}  "
              f"max PW {max(entry['max_pw_q_us'], entry['max_pw_h_us']):.0f} us")
    env.close()
    oracle = results.get("oracle", {"available": False})
    if oracle["available"]:
        for entry in results.values():
            if entry["available"]:
                entry.update(ratio_summary(entry, oracle))
    scenario = {"env_kwargs": {**spec["env"], "subject": leg.name}, "quadriceps_fcm_n": leg.quadriceps.fcm_n,
                "policies": results}
    return scenario, trajectories


def sac_track_finding(res: dict, models: dict) -> Finding:
    """SAC on the nominal track: NRMSD, E_mus against the oracle's, and training wall time."""
    name = "SAC on nominal track S6L"
    target = (f"NRMSD <= {SAC_TRACK_NRMSD_PCT:g} %, E_mus <= {SAC_TRACK_EMUS_RATIO:g} x the oracle's, "
              f"trained in <= {SAC_TRACK_MAX_MINUTES:g} min")
    track = res["track_S6L"]["policies"]
    sac, oracle = track["SAC"], track["oracle"]
    if not sac["available"]:
        return Finding(name, target, note=sac["reason"])
    measured = {"nrmsd_pct": sac["nrmsd_pct"]}
    holds = sac["nrmsd_pct"] <= SAC_TRACK_NRMSD_PCT
    note = ""
    if oracle["available"]:
        measured.update(e_mus=sac["e_mus"], oracle_e_mus=oracle["e_mus"], e_mus_ratio=sac["e_mus"] / oracle["e_mus"])
        holds = holds and measured["e_mus_ratio"] <= SAC_TRACK_EMUS_RATIO
    else:
        holds, note = (None if holds else False), "E_mus ratio not measurable: no oracle pattern"
    cfg = models.get(SCENARIO_SAC_TRACK)
    if cfg and "wall_time_s" in cfg:
        measured.update(train_min=cfg["wall_time_s"] / 60.0, train_steps=cfg.get("timesteps_done"))
        holds = False if measured["train_min"] > SAC_TRACK_MAX_MINUTES else holds
    return Finding(name, target, measured, holds, note)


def closed_loop_finding(policy: str, leg: str, p: dict, o: dict) -> Finding:
    """One policy on one leg's repetitive task with fatigue, judged by its rule (``JUDGED_CLOSED_LOOP``) on
    the NRMSD ratio to the oracle over its training seeds."""
    rule = JUDGED_CLOSED_LOOP[policy]
    limit = CLOSED_LOOP_NRMSD_RATIO
    target = (f"95 % interval of the NRMSD ratio's IQM over training seeds wholly below {limit:g} x the open-loop "
              f"oracle's" if rule == "interval" else f"NRMSD (IQM over training seeds) <= {limit:g} x the open-loop "
              "oracle's, 95 % interval stated")
    name = f"{policy}, repetitive + fatigue, {leg}"
    if not (p["available"] and o["available"]):
        return Finding(name, target, note="; ".join(x["reason"] for x in (p, o) if not x["available"]))
    summary = p if "ratio_iqm" in p else ratio_summary(p, o)
    (lo, hi), n_seeds = summary["ratio_ci95"], summary["training_seeds"]
    measured = {"nrmsd_pct": p.get("nrmsd_pct_iqm", p["nrmsd_pct"]), "oracle_nrmsd_pct": o["nrmsd_pct"],
                "ratio_iqm": summary["ratio_iqm"], "ratio_ci95": (lo, hi),
                "training_seeds": n_seeds if policy in LEARNED else None}
    measured = {k: v for k, v in measured.items() if v is not None}
    holds = hi < limit if rule == "interval" else summary["ratio_iqm"] <= limit
    if policy in LEARNED and n_seeds < MIN_TRAINING_SEEDS:
        return Finding(name, target, measured, None, f"{n_seeds} training seed(s) found; the target is judged over "
                                                     f"{MIN_TRAINING_SEEDS}")
    return Finding(name, target, measured, bool(holds))


def closed_loop_findings(res: dict) -> list[Finding]:
    """Each closed-loop policy on each leg's repetitive task with fatigue: its NRMSD against the oracle's."""
    return [closed_loop_finding(policy, leg, pol[policy], pol["oracle"])
            for policy in JUDGED_CLOSED_LOOP for leg in SUBJECTS
            for pol in [res[f"repetitive_fatigue_{leg}"]["policies"]] if policy in pol]


def aggregate_over_legs(res: dict, policies: Iterable[str] = POLICIES) -> dict:
    """policy -> its NRMSD ratio to the oracle pooled over the five legs' repetitive task with fatigue
    (a runs x legs matrix): IQM and 95 % stratified-bootstrap interval, the probability of improvement over
    the oracle and over MPC (a run improves on another with a lower ratio on the same leg), ``scores`` (the
    matrix, for the performance profile); ``{"reason": ...}`` where a leg lacks it or the runs differ."""
    legs = [res.get(f"repetitive_fatigue_{leg}", {}).get("policies", {}) for leg in SUBJECTS]
    scores, out = {}, {}
    for policy in policies:
        entries = [(pol.get(policy, {"available": False, "reason": "not run"}), pol.get("oracle", {})) for pol in legs]
        missing = [x.get("reason", "no oracle") for pair in entries for x in pair if not x.get("available")]
        if missing:
            out[policy] = {"reason": missing[0]}
            continue
        runs = [ratio_runs(p, o).reshape(-1) for p, o in entries]
        if len({len(r) for r in runs}) > 1:
            out[policy] = {"reason": "not the same runs on every leg"}
            continue
        scores[policy] = np.column_stack(runs)
    for policy, m in scores.items():
        value, lo, hi = aggregate.iqm_interval(m)
        improvement = {other: _plain(aggregate.probability_of_improvement(m, scores[other]))
                       for other in ("oracle", "MPC") if other in scores and other != policy}
        out[policy] = {"runs": m.shape[0], "legs": m.shape[1], "ratio_iqm": _plain(value),
                       "ratio_ci95": [_plain(lo), _plain(hi)], "probability_of_improvement": improvement,
                       "scores": [[_plain(v) for v in row] for row in m]}
    return out


def findings(res: dict, models: dict | None = None) -> list[Finding]:
    """Each target against what was measured. ``models`` (stem -> train.py config) adds the SAC track
    model's training wall time."""
    return [sac_track_finding(res, models or {}), *closed_loop_findings(res)]


def drawn_legs(subjects: list[str]) -> str:
    """'5 legs' when each leg is drawn once, else each leg with its share of the draws ('S9L x3/7')."""
    if len(set(subjects)) == len(subjects):
        return f"{len(subjects)} legs"
    counts = {name: subjects.count(name) for name in dict.fromkeys(subjects)}
    return "legs " + " ".join(f"{name} x{n}/{len(subjects)}" if n > 1 else name for name, n in counts.items())


def training_setting(config: dict) -> str:
    """What a model was trained on, read from its train.py config: task, legs and Fcm, fatigue, the
    training reward's w_co and the action wrapper."""
    import inspect

    from fes_gym.envs.knee_fes import RANDOMIZE_FCM_MARGIN, KneeFESEnv

    kw = config.get("env_kwargs", {})
    w_co = kw.get("w_co", inspect.signature(KneeFESEnv.__init__).parameters["w_co"].default)
    randomize = kw.get("randomize")
    if randomize:
        opts = randomize if isinstance(randomize, dict) else {}
        around = "the identified" if opts.get("fcm_around") == "first" else "the identified and validation-day"
        margin = 100 * float(opts.get("fcm_margin", RANDOMIZE_FCM_MARGIN))
        legs = f"{drawn_legs(opts.get('subjects', SUBJECTS))} drawn, Fcm within {margin:g} % of {around} values"
    else:
        legs = f"{kw.get('subject', '?')}, Fcm {kw.get('fcm', 'first')}"
    wrapper = config.get("hyperparameters", {}).get("env_wrapper") or "none"
    return (f"{kw.get('task', '?')}, {legs}, fatigue {'on' if kw.get('fatigue') else 'off'}, "
            f"training reward w_co {w_co:g}, wrapper {wrapper}")


def read_models(models_dir: Path) -> tuple[dict, dict]:
    """(stem -> train.py config, stem -> (env steps, periodic-evaluation return)) of the models in
    ``models_dir``; a config gets ``best_eval``: where the best periodic evaluation was."""

    models, curves = {}, {}
    for cfg_path in sorted(models_dir.glob("*.json")):
        models[cfg_path.stem] = json.loads(cfg_path.read_text(encoding="utf-8"))
    for stem in models:
        path = models_dir / f"{stem}_progress.csv"
        if path.exists() and (curve := read_progress(path))[0]:
            curves[stem] = curve
            best = int(np.argmax(curve[1]))
            models[stem]["best_eval"] = {"timesteps": curve[0][best], "return": curve[1][best]}
    return models, curves


def read_progress(path: Path) -> tuple[list[int], list[float]]:
    """(env steps, periodic-evaluation return) of a train.py progress CSV (SB3's logger columns)."""
    import csv

    with path.open(encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r.get("eval/mean_reward")]
    return [int(float(r["time/total_timesteps"])) for r in rows], [float(r["eval/mean_reward"]) for r in rows]


def machine() -> dict:
    """The run's CPU cores and torch threads (measured, for the report)."""
    import torch

    return {"cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads()}


def run_evaluation(command: str, sources: Sources, *, bench: bool = True, only: Iterable[str] | None = None,
                   policies: Iterable[str] = POLICIES) -> Evaluation:
    """Run the comparison (``only``: those scenarios; ``policies``: those policies) and judge the targets
    (where the scenarios they need were run)."""
    start = time.perf_counter()
    sources.check(policies)
    chosen = scenarios()
    if only is not None:
        unknown = sorted(set(only) - set(chosen))
        if unknown:
            raise ValueError(f"unknown scenario(s) {', '.join(unknown)}; known: {', '.join(chosen)}")
        chosen = {n: s for n, s in chosen.items() if n in set(only)}
    policies = tuple(policies)
    res, traj = {}, {}
    from fes_gym.synthesis.runtime import single_threaded

    with single_threaded():  # the MPC's re-plans and the oracle's solves: threads only contend (runtime)
        for name, spec in chosen.items():
            res[name], traj[name] = run_scenario(name, spec, sources, policies)
    models, curves = read_models(sources.models_dir)
    judged = findings(res, models) if set(scenarios()) <= set(res) and set(POLICIES) <= set(policies) else []
    pooled = aggregate_over_legs(res, policies)
    env_bench = None
    if bench:
        from fes_gym.envs.bench import bench_env

        env_bench = bench_env()
    return Evaluation(command, res, traj, judged, models, curves, machine(), env_bench,
                      round(time.perf_counter() - start, 1), pooled)
