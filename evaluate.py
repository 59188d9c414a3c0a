"""Compare the controllers of KneeFES-v0: open-loop oracle, MPC, PID, PPO, SAC and residual SAC.

    python evaluate.py [--train-missing] [--no-synthesize] [--out results] [--no-bench]

Scenarios: nominal ``track`` on S6L; ``repetitive`` with fatigue on each of the five legs (quadriceps
only, Fcm first-identified: the oracle was planned on that leg without fatigue); legs the agents were
not trained on (``track`` on S10R, ``repetitive`` with fatigue on the unseen leg file
``agents/legs/U1.toml``). Every policy runs in the same environment, one deterministic episode each.
The oracle replays the committed pattern of ``results/synthesis/patterns/``; where none is committed
(the unseen leg) it is synthesised now (seconds; ``--no-synthesize`` reports it unavailable instead).
A policy that is not available (no committed model, no pattern, no MPC) is reported as such, with
the reason. Writes ``results/evaluation.md``, ``results/evaluation.json`` and
``results/figures/eval_*.png``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import fes_gym  # noqa: F401  (registers KneeFES-v0)
from agents.base import Policy, rollout
from agents.oracle import OracleReplay
from agents.pid import PIDPolicy
from agents.residual import RESIDUAL_RANGE_DEG
from fes_gym.io import ProtocolError, read_protocol
from fes_gym.subjects import SUBJECTS

ROOT = Path(__file__).resolve().parent
MODELS_DIR = ROOT / "results" / "models"
PATTERNS_DIR = ROOT / "results" / "synthesis" / "patterns"
UNSEEN_LEG = ROOT / "agents" / "legs" / "U1.toml"
POLICIES = ("oracle", "MPC", "PID", "PPO", "SAC", "SAC-res", "SAC-res-s1")
METRIC_KEYS = ("nrmsd_pct", "e_mus", "e_art_w", "mean_r_co", "max_pw_q_us", "max_pw_h_us", "return",
               "terminated", "n_clipped")
# targets of issue 4
SAC_TRACK_NRMSD_PCT = 5.0
SAC_TRACK_EMUS_RATIO = 1.5
CLOSED_LOOP_NRMSD_RATIO = 0.5
SAC_TRACK_MAX_MINUTES = 30.0
SCENARIO_SAC_TRACK = "sac_track_S6L"


# SAC-res: SAC acting as a correction of the oracle's feedforward (agents/residual.py), repetitive only;
# SAC-res-s1: the same training command with --seed 1 (how much the result depends on the training seed)
REPETITIVE_MODELS = {"SAC": "sac_repetitive_fatigue_random", "PPO": "ppo_repetitive_fatigue_random",
                     "SAC-res": "sac_residual_repetitive_fatigue_random",
                     "SAC-res-s1": "sac_residual_repetitive_fatigue_random_seed1"}


# sensor-noise scenarios: the two legs where closed loop is hardest (S9L: most sensitive, S9R: weakest)
NOISY_LEGS = ("S9L", "S9R")
NOISE_DEG = 0.3  # s.d. of the measured angle (the seed's sensor: 0.2-0.5 deg)
NOISE_SEEDS = 5


def scenarios() -> dict[str, dict]:
    """name -> (env kwargs, the oracle pattern's strategy, the model stem of each agent)."""
    track = {"task": "track", "muscles": "both", "fcm": "first"}
    rep = {"task": "repetitive", "muscles": "quadriceps", "fcm": "first", "fatigue": True}
    out = {"track_S6L": {"env": {**track, "subject": "S6L"}, "strategy": "strategy1",
                         "models": {"SAC": "sac_track_S6L", "PPO": "ppo_track_S6L"}}}
    for leg in SUBJECTS:
        out[f"repetitive_fatigue_{leg}"] = {"env": {**rep, "subject": leg}, "strategy": "reduced",
                                            "models": REPETITIVE_MODELS}
    out["unseen_track_S10R"] = {"env": {**track, "subject": "S10R"}, "strategy": "strategy1",
                                "models": {"SAC": "sac_track_S6L", "PPO": "ppo_track_S6L"}}
    out["unseen_repetitive_fatigue_U1"] = {"env": {**rep, "subject": str(UNSEEN_LEG)}, "strategy": "reduced",
                                           "models": REPETITIVE_MODELS}
    for leg in NOISY_LEGS:  # a real angle sensor: the closed-loop policies over several noise draws
        out[f"noisy_repetitive_fatigue_{leg}"] = {"env": {**rep, "subject": leg, "obs_noise_deg": NOISE_DEG},
                                                  "strategy": "reduced", "models": REPETITIVE_MODELS,
                                                  "seeds": list(range(NOISE_SEEDS))}
    return out


class Unavailable(Exception):
    """A policy that cannot be run in a scenario; the message says why."""


def find_pattern(subject: str, strategy: str, fcm: str) -> Path:
    """The synthesised pattern of (subject, strategy) planned on the ``fcm`` leg, by its metadata."""
    if not PATTERNS_DIR.is_dir():
        raise Unavailable(f"no synthesised patterns ({PATTERNS_DIR.relative_to(ROOT)} is missing)")
    for path in sorted(PATTERNS_DIR.glob("*.csv")):
        try:
            meta = read_protocol(path).metadata
        except ProtocolError:
            continue
        weighting_ok = strategy != "strategy1" or meta.get("weighting", "1") == "1"
        if (meta.get("subject") == subject and meta.get("strategy") == strategy
                and meta.get("fcm", "first") == fcm and weighting_ok):
            return path
    raise Unavailable(f"no {strategy} pattern for {subject} (fcm {fcm}) in {PATTERNS_DIR.relative_to(ROOT)}")


def synthesize_pattern(env, strategy: str) -> OracleReplay:
    """Run the synthesis now (the default, unless ``--no-synthesize``) for a leg that has no committed pattern."""
    try:
        from fes_gym.synthesis import SynthesisFailed
    except ImportError as exc:
        raise Unavailable(f"fes_gym.synthesis is not importable ({exc})") from None
    try:
        return OracleReplay.synthesised(env.unwrapped.leg, strategy)
    except SynthesisFailed as exc:
        raise Unavailable(str(exc)) from None


def make_mpc(env) -> Policy:
    """The synthesis package's MPC (``fes_gym.synthesis.mpc.MPCController``) behind the policy interface:
    it plans with the env's nominal leg (fatigue, when on, is a model error it has to absorb) against
    the env's reference, on the env's control interval."""
    try:
        from fes_gym.synthesis.mpc import MPCController
    except ImportError as exc:
        raise Unavailable(f"no MPC controller (fes_gym.synthesis.mpc: {exc})") from None
    from agents.mpc import MPCPolicy

    def build(e):
        muscles = (0,) if e.muscles == "quadriceps" else (0, 1)
        return MPCController(e.leg, e.reference_deg, muscles=muscles, control_dt_s=e.control_dt)

    return MPCPolicy(build)


def load_agent(stem: str, env, train_missing: bool) -> Policy:
    from agents.sb3 import SB3Policy

    path = MODELS_DIR / f"{stem}.zip"
    if not path.exists() and train_missing:
        train_short(stem, path)
    if not path.exists():
        raise Unavailable(f"no committed model {path.relative_to(ROOT)} (run train.py, or evaluate.py --train-missing)")
    agent = SB3Policy(path)
    obs_shape, act_shape = agent.env_observation_shape, agent.model.action_space.shape
    if obs_shape != env.observation_space.shape or act_shape != env.action_space.shape:
        raise Unavailable(f"{path.name} expects observations {obs_shape} and actions {act_shape}, "
                          f"the scenario has {env.observation_space.shape} and {env.action_space.shape}")
    return agent


def train_short(stem: str, path: Path) -> None:
    """A 2-minute model (``--train-missing``): enough to run the comparison, not to meet a target."""
    import train

    algo, *words = stem.split("_")
    task = "repetitive" if "repetitive" in words else "track"
    argv = ["--algo", algo, "--task", task, "--timesteps", "20000", "--max-minutes", "2", "--name", stem,
            "--out-dir", str(path.parent)]
    if "fatigue" in stem:
        argv.append("--fatigue")
    if "random" in stem:
        argv.append("--randomize")
    if "residual" in stem:
        from agents.sb3 import RESIDUAL_WRAPPER

        argv += ["--env-wrapper", RESIDUAL_WRAPPER]
    if words[-1].startswith("seed") and words[-1][4:].isdigit():  # e.g. ..._seed1: the seed it names
        argv += ["--seed", words[-1][4:]]
    train.main(argv)


def run_scenario(name: str, spec: dict, args) -> tuple[dict, dict]:
    env = gym.make("fes_gym:KneeFES-v0", **spec["env"])
    leg = env.unwrapped.leg
    results, trajectories = {}, {}
    for policy_name in POLICIES:
        start = time.perf_counter()
        try:
            if policy_name == "oracle":
                try:
                    policy = OracleReplay.from_protocol(find_pattern(leg.name, spec["strategy"], spec["env"]["fcm"]))
                except Unavailable:
                    if not args.synthesize:
                        raise
                    policy = synthesize_pattern(env, spec["strategy"])
            elif policy_name == "MPC":
                policy = make_mpc(env)
            elif policy_name == "PID":
                policy = PIDPolicy()
            elif policy_name not in spec["models"]:
                raise Unavailable(f"no {policy_name} model for this task (trained on repetitive only)")
            else:
                policy = load_agent(spec["models"][policy_name], env, args.train_missing)
            runs = [rollout(env, policy, seed=seed) for seed in spec.get("seeds", [0])]
            metrics, traj = runs[0]
        except Unavailable as exc:
            results[policy_name] = {"available": False, "reason": str(exc)}
            print(f"  {name:32s} {policy_name:6s} unavailable: {exc}")
            continue
        entry = {"available": True, **{k: _plain(metrics[k]) for k in METRIC_KEYS}}
        if len(runs) > 1:  # several noise draws: NRMSD of each, its mean and s.d.
            nrmsd = [m["nrmsd_pct"] for m, _ in runs]
            entry.update(nrmsd_pct_seeds=[_plain(v) for v in nrmsd], nrmsd_pct_mean=_plain(np.mean(nrmsd)),
                         nrmsd_pct_sd=_plain(np.std(nrmsd, ddof=1)),
                         max_pw_q_us=_plain(max(m["max_pw_q_us"] for m, _ in runs)),
                         max_pw_h_us=_plain(max(m["max_pw_h_us"] for m, _ in runs)))
        entry["source"] = getattr(policy, "source", "") or getattr(policy, "config", {}).get("command", "")
        entry["wall_s"] = round(time.perf_counter() - start, 2)
        results[policy_name] = entry
        trajectories[policy_name] = traj
        print(f"  {name:32s} {policy_name:6s} NRMSD {entry['nrmsd_pct']:6.2f} %  E_mus {entry['e_mus']:.3f}  "
              f"R_co {entry['mean_r_co']:.3f}  max PW {max(entry['max_pw_q_us'], entry['max_pw_h_us']):.0f} us")
    env.close()
    return {"env_kwargs": {**spec["env"], "subject": leg.name}, "policies": results}, trajectories


def _plain(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    return round(float(v), 5)


def check_targets(res: dict, models: dict | None = None) -> list[dict]:
    """Each target of issue 4 against what was measured: met, missed or not measurable. ``models``
    (stem -> train.py config) adds the SAC track model's training wall time (<= 30 min)."""
    out = []
    track = res["track_S6L"]["policies"]
    sac, oracle = track["SAC"], track["oracle"]
    if sac["available"]:
        ok = sac["nrmsd_pct"] <= SAC_TRACK_NRMSD_PCT
        detail = f"SAC NRMSD {sac['nrmsd_pct']:.2f} % (target <= {SAC_TRACK_NRMSD_PCT:g} %)"
        if oracle["available"]:
            ratio = sac["e_mus"] / oracle["e_mus"]
            ok = ok and ratio <= SAC_TRACK_EMUS_RATIO
            detail += f"; E_mus {sac['e_mus']:.3f} = {ratio:.2f} x oracle {oracle['e_mus']:.3f} (target <= {SAC_TRACK_EMUS_RATIO:g} x)"
        else:
            ok = None if ok else False
            detail += "; E_mus ratio not measurable: no oracle pattern"
        cfg = (models or {}).get(SCENARIO_SAC_TRACK)
        if cfg and "wall_time_s" in cfg:
            minutes = cfg["wall_time_s"] / 60.0
            if minutes > SAC_TRACK_MAX_MINUTES:
                ok = False
            detail += (f"; trained {minutes:.1f} min, {cfg.get('timesteps_done', '?')} steps "
                       f"(target <= {SAC_TRACK_MAX_MINUTES:g} min on 2 cores)")
        out.append({"target": "SAC on nominal track S6L", "met": ok, "detail": detail})
    else:
        out.append({"target": "SAC on nominal track S6L", "met": None, "detail": sac["reason"]})
    for policy in ("SAC", "SAC-res", "SAC-res-s1", "MPC"):
        for leg in SUBJECTS:
            pol = res[f"repetitive_fatigue_{leg}"]["policies"]
            if policy not in pol:
                continue
            p, o = pol[policy], pol["oracle"]
            label = f"{policy} <= {CLOSED_LOOP_NRMSD_RATIO:g} x oracle NRMSD, repetitive + fatigue, {leg}"
            if not (p["available"] and o["available"]):
                out.append({"target": label, "met": None,
                            "detail": "; ".join(x["reason"] for x in (p, o) if not x["available"])})
                continue
            ratio = p["nrmsd_pct"] / o["nrmsd_pct"]
            out.append({"target": label, "met": ratio <= CLOSED_LOOP_NRMSD_RATIO,
                        "detail": f"{p['nrmsd_pct']:.2f} % vs oracle {o['nrmsd_pct']:.2f} % (ratio {ratio:.2f})"})
    return out


def plot_scenario(name: str, scenario: dict, trajectories: dict, fig_dir: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ref_drawn = False
    for i, (policy, tr) in enumerate(trajectories.items()):
        colour = f"C{POLICIES.index(policy)}"
        if not ref_drawn:
            axes[0].plot(tr["t_s"], tr["ref_deg"], "k--", lw=1.5, label="reference")
            ref_drawn = True
        axes[0].plot(tr["t_s"], tr["theta_deg"], color=colour, label=policy)
        axes[1].step(tr["t_s"], tr["pw_q_us"], where="post", color=colour, label=policy)
        axes[2].step(tr["t_s"], tr["pw_h_us"], where="post", color=colour, label=policy)
    axes[0].invert_yaxis()
    axes[0].set_ylabel("knee angle (deg)\n0 = full extension")
    axes[1].set_ylabel("quadriceps PW (us)")
    axes[2].set_ylabel("hamstrings PW (us)")
    axes[2].set_xlabel("time (s)")
    axes[0].legend(fontsize=8, ncol=3)
    kw = scenario["env_kwargs"]
    fig.suptitle(f"{name}: {kw['task']} on {kw['subject']}" + (" with fatigue" if kw.get("fatigue") else ""))
    fig.tight_layout()
    path = fig_dir / f"eval_{name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_criteria(res: dict, fig_dir: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res)
    keys = (("nrmsd_pct", "NRMSD (%)"), ("e_mus", "E_mus"), ("mean_r_co", "mean R_co"))
    fig, axes = plt.subplots(len(keys), 1, figsize=(12, 9), sharex=True)
    width = 0.8 / len(POLICIES)
    x = np.arange(len(names))
    for ax, (key, label) in zip(axes, keys):
        for j, policy in enumerate(POLICIES):
            vals = [res[n]["policies"][policy].get(key, math.nan) if res[n]["policies"][policy]["available"]
                    else math.nan for n in names]
            ax.bar(x + (j - len(POLICIES) / 2 + 0.5) * width, vals, width, label=policy, color=f"C{j}")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8, ncol=len(POLICIES))
    axes[-1].set_xticks(x, [n.replace("_", "\n", 1) for n in names], fontsize=7)
    fig.suptitle("KneeFES-v0: criteria per policy and scenario (missing bar: policy unavailable)")
    fig.tight_layout()
    path = fig_dir / "eval_criteria.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def read_curves(models: dict) -> dict[str, tuple[list[int], list[float]]]:
    """stem -> (env steps, periodic-evaluation return) from each committed model's progress CSV."""
    import csv

    curves = {}
    for stem in models:
        path = MODELS_DIR / f"{stem}_progress.csv"
        if not path.exists():
            continue
        with path.open(encoding="utf-8") as f:
            rows = [r for r in csv.DictReader(f) if r.get("eval/mean_reward")]
        if rows:
            curves[stem] = ([int(float(r["time/total_timesteps"])) for r in rows],
                            [float(r["eval/mean_reward"]) for r in rows])
    return curves


def plot_learning_curves(curves: dict, fig_dir: Path) -> Path | None:
    """Periodic-evaluation return against env steps of every committed model (its progress CSV)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not curves:
        return None
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for stem, (x, y) in curves.items():
        ax.plot(x, y, marker=".", label=stem)
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return (minus the paper's cost)")
    ax.set_title("Learning curves (deterministic evaluation episodes during training)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = fig_dir / "learning_curves.png"
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def write_markdown(report: dict, path: Path) -> None:
    lines = ["# KneeFES-v0: controller comparison", "",
             f"Written by `{report['command']}` in {report['wall_s'] / 60:.1f} min (no training; shared 2-core "
             "machine, one torch thread). One deterministic episode per policy and scenario, in the same",
             "environment (criteria over the 20 Hz control grid from t = 0; the return is minus the paper's",
             "cost, w_co = 0, whatever reward a model was trained on). The oracle replays the pattern synthesised",
             "on the nominal first-identified leg without fatigue (strategy 1 weighting1 for `track`, the reduced",
             "system for `repetitive`): the committed `results/synthesis/patterns/` file, or synthesised now",
             "where none is committed (the unseen legs; the note says which). `repetitive` runs with the SPEC",
             "fatigue model on, which neither the oracle nor the MPC's model has (the MPC re-estimates the",
             "quadriceps Fcm online). Unseen legs: the track models were trained on S6L only (S10R unseen); the",
             "repetitive models on the five legs with random Fcm (U1, `agents/legs/U1.toml`, unseen).",
             "SAC was trained through `agents.wrappers.RectifiedPW` (PW = max(b, 0) PW_max) with a co-contraction",
             "term w_co = 1 in its training reward (agents/hyperparams.yaml); PPO on the plain env and reward.",
             "SAC-res is SAC trained from scratch as a correction of the oracle's feedforward",
             f"(`agents/residual.py`: PW = clip(PW_oracle(t) + b {RESIDUAL_RANGE_DEG:g} deg / s, 0, PW_max), s the nominal",
             "model's knee-angle sensitivity in deg/us; the feedforward, the tracking error and its integral are",
             "added to its observation; b = 0 is the oracle exactly). Its feedforward is the reduced-system",
             "pattern synthesised for the episode's leg, as the oracle's is; it trained on the five legs with Fcm",
             "drawn within 20 % of the identified value and the SPEC fatigue on. SAC-res-s1: the same command with",
             "`--seed 1` (and 22 instead of 25 minutes), to show how much the result depends on the training seed.",
             "Largest PW is over both muscles.", "", "## Targets", "",
             "| target | met | measured |", "|---|---|---|"]
    for t in report["targets"]:
        met = {True: "yes", False: "**no**", None: "not measurable"}[t["met"]]
        lines.append(f"| {t['target']} | {met} | {t['detail']} |")
    bench = report.get("env_bench")
    if bench:
        lines += ["", f"Environment throughput (one env, random actions, this machine, shared CPU): "
                      f"{bench['steps_per_s']:,.0f} steps/s (target >= 10,000)."]
    lines += ["", "## Trained models", "", "| model | command | env steps | wall time | saved |", "|---|---|---|---|---|"]
    for stem, cfg in report["models"].items():
        be = cfg.get("best_eval")
        best = f" (at {be['timesteps']:,} steps, training-reward return {be['return']:.2f})" if be and cfg.get("saved", "").startswith("best") else ""
        command, steps = f"`{cfg.get('command', '?')}`", f"{cfg.get('timesteps_done', '?')}"
        wall = f"{cfg.get('wall_time_s', 0) / 60:.1f} min"
        prev = cfg.get("init_from")
        if prev:  # a continued run: both commands, both step counts, both wall times
            command = f"`{prev.get('command')}`, then {command}"
            steps = f"{prev.get('timesteps_done')} + {steps}"
            wall = f"{(prev.get('wall_time_s') or 0) / 60:.1f} + {wall} = {cfg.get('wall_time_total_s', 0) / 60:.1f} min"
        lines.append(f"| `{stem}.zip` | {command} | {steps} | {wall} ({cfg.get('torch_threads', '?')} torch thread) | "
                     f"{cfg.get('saved', '?')}{best} |")
    records = sorted((ROOT / "results" / "logs").glob("*.json"))
    if records:
        lines += ["", "Training runs kept as records in `results/logs/`:", ""]
        used = {(m.get("command"), m.get("timesteps_done")) for m in report["models"].values()}
        for rec in records:
            cfg = json.loads(rec.read_text(encoding="utf-8"))
            role = "the committed model's run" if (cfg.get("command"), cfg.get("timesteps_done")) in used else "not used"
            lines.append(f"- `{rec.name}`: `{cfg.get('command', '?')}`, {cfg.get('timesteps_done', '?')} steps in "
                         f"{cfg.get('wall_time_s', 0) / 60:.1f} min ({role})")
    for name, sc in report["scenarios"].items():
        kw = sc["env_kwargs"]
        lines += ["", f"## {name}", "", f"`{json.dumps(kw)}`", ""]
        n_seeds = max((len(r.get("nrmsd_pct_seeds", [0])) for r in sc["policies"].values()), default=1)
        if n_seeds > 1:
            lines += [f"NRMSD: mean +- s.d. over {n_seeds} draws of the sensor noise (env seeds 0-{n_seeds - 1}); "
                      "largest PW over all draws; the other columns are seed 0's.", ""]
        lines += ["| policy | NRMSD (%) | E_mus | E_art (W) | mean R_co | largest PW (us) | return | note |",
                  "|---|---|---|---|---|---|---|---|"]
        for policy, r in sc["policies"].items():
            if not r["available"]:
                lines.append(f"| {policy} | - | - | - | - | - | - | unavailable: {r['reason']} |")
                continue
            note = "left the safe range" if r["terminated"] else ""
            if policy == "oracle" and r.get("source"):
                src = r["source"]
                note = (note + "; " if note else "") + (src if src.startswith("synthesised") else f"pattern `{Path(src).name}`")
            nrmsd = (f"{r['nrmsd_pct_mean']:.2f} +- {r['nrmsd_pct_sd']:.2f}" if "nrmsd_pct_mean" in r
                     else f"{r['nrmsd_pct']:.2f}")
            lines.append(f"| {policy} | {nrmsd} | {r['e_mus']:.3f} | {r['e_art_w']:.3f} | "
                         f"{r['mean_r_co']:.3f} | {max(r['max_pw_q_us'], r['max_pw_h_us']):.0f} | "
                         f"{r['return']:.1f} | {note} |")
        lines.append(f"\n![{name}](figures/eval_{name}.png)")
    if report.get("learning_curves"):
        lines.append("\n![learning curves](figures/learning_curves.png)")
    lines += ["", "![criteria](figures/eval_criteria.png)", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    from train import OneLineParser

    p = OneLineParser(prog="evaluate.py", description=__doc__.split("\n")[0])
    p.add_argument("--train-missing", action="store_true", help="train a 2-minute model where none is committed")
    p.add_argument("--no-synthesize", dest="synthesize", action="store_false",
                   help="report the oracle unavailable where no pattern is committed (default: synthesise it now)")
    p.add_argument("--out", type=Path, default=ROOT / "results")
    p.add_argument("--no-bench", action="store_true", help="skip the environment throughput measurement")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    start = time.perf_counter()
    fig_dir = args.out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    res = {}
    for name, spec in scenarios().items():
        res[name], traj = run_scenario(name, spec, args)
        if traj:
            plot_scenario(name, res[name], traj, fig_dir)
    plot_criteria(res, fig_dir)
    models = {}
    for cfg_path in sorted(MODELS_DIR.glob("*.json")):
        models[cfg_path.stem] = json.loads(cfg_path.read_text(encoding="utf-8"))
    curves = read_curves(models)
    for stem, (steps, returns) in curves.items():  # where the saved best model was evaluated
        best = int(np.argmax(returns))
        models[stem]["best_eval"] = {"timesteps": steps[best], "return": returns[best]}
    command = "python evaluate.py" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv))
    report = {"command": command, "scenarios": res, "targets": check_targets(res, models), "models": models,
              "learning_curves": plot_learning_curves(curves, fig_dir) is not None}
    if not args.no_bench:
        from fes_gym.envs.bench import bench_env

        report["env_bench"] = bench_env()
    report["wall_s"] = round(time.perf_counter() - start, 1)
    (args.out / "evaluation.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    write_markdown(report, args.out / "evaluation.md")
    print(f"wrote {args.out / 'evaluation.md'}, {args.out / 'evaluation.json'} and {fig_dir}/eval_*.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
