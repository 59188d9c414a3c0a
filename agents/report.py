"""``results/evaluation.md`` rendered from an ``agents.evaluation.Evaluation`` (nothing here measures or judges)."""

from __future__ import annotations

import json
from pathlib import Path

from agents.evaluation import Evaluation, training_setting
from agents.residual import RESIDUAL_RANGE_DEG
from fes_gym.findings import holds_text, measured_text

# how each measured quantity of a finding is written: label, format, unit
MEASURED_FORMAT = {
    "nrmsd_pct": ("NRMSD", ".2f", " %"), "oracle_nrmsd_pct": ("oracle's NRMSD", ".2f", " %"),
    "ratio": ("ratio", ".2f", ""), "e_mus": ("E_mus", ".3f", ""), "oracle_e_mus": ("oracle's E_mus", ".3f", ""),
    "e_mus_ratio": ("E_mus ratio", ".2f", " x"), "train_min": ("trained", ".1f", " min"),
    "train_steps": ("env steps", "", ""),
}

METHOD = """One deterministic episode per policy and scenario, in the same environment (criteria over the
20 Hz control grid from t = 0; the return is minus the paper's cost, w_co = 0, whatever reward a model
was trained on). The oracle replays the pattern synthesised on the nominal first-identified leg without
fatigue (strategy 1 weighting1 for `track`, the reduced system for `repetitive`): the committed
`results/synthesis/patterns/` file, or synthesised now where none is committed (the unseen legs; the
note says which). `repetitive` runs with the SPEC 2 fatigue model on, which neither the oracle nor the
MPC's model has (the MPC re-estimates the quadriceps Fcm online). Unseen legs: the track models were
trained on S6L only (S10R unseen); the repetitive models on the five legs with random Fcm (U1,
`agents/legs/U1.toml`, unseen). What each model was trained on (task, legs and Fcm, fatigue, the
training reward's co-contraction weight w_co, the action wrapper, e.g. `agents.wrappers.RectifiedPW`:
PW = max(b, 0) PW_max) is read from its config under Trained models. SAC-res is SAC trained from scratch as a
correction of the oracle's feedforward (`agents/residual.py`: PW = clip(PW_oracle(t) + b {range:g} deg / s,
0, PW_max), s the nominal model's knee-angle sensitivity in deg/us; the feedforward, the tracking error
and its integral are added to its observation; b = 0 is the oracle exactly). Its feedforward is the
reduced-system pattern synthesised for the episode's leg, as the oracle's is. SAC-res-s1: the
same training command with another `--seed` (commands and wall times under Trained models), to show
how much the result depends on the training seed. Largest PW is over both muscles."""


def findings_lines(evaluation: Evaluation) -> list[str]:
    lines = ["## Targets", "", "| judged | target | verdict | measured |", "|---|---|---|---|"]
    lines += [f"| {f.name} | {f.target} | {holds_text(f)} | {measured_text(f, MEASURED_FORMAT)} |"
              for f in evaluation.findings]
    bench = evaluation.env_bench
    if bench:
        lines += ["", f"Environment throughput (one env, random actions, this run's machine): "
                      f"{bench['steps_per_s']:,.0f} steps/s (target >= 10,000)."]
    return lines


def model_row(stem: str, cfg: dict) -> str:
    be = cfg.get("best_eval")
    best = (f" (at {be['timesteps']:,} steps, training-reward return {be['return']:.2f})"
            if be and cfg.get("saved", "").startswith("best") else "")
    command, steps = f"`{cfg.get('command', '?')}`", f"{cfg.get('timesteps_done', '?')}"
    wall = f"{cfg.get('wall_time_s', 0) / 60:.1f} min"
    prev = cfg.get("init_from")
    if prev:  # a continued run: both commands, both step counts, both wall times
        command = f"`{prev.get('command')}`, then {command}"
        steps = f"{prev.get('timesteps_done')} + {steps}"
        wall = f"{(prev.get('wall_time_s') or 0) / 60:.1f} + {wall} = {cfg.get('wall_time_total_s', 0) / 60:.1f} min"
    cores = f", {cfg['cpu_count']} cores" if cfg.get("cpu_count") else ""
    return (f"| `{stem}.zip` | {training_setting(cfg)} | {command} | {steps} | {wall} "
            f"({cfg.get('torch_threads', '?')} torch thread{cores}) | {cfg.get('saved', '?')}{best} |")


def models_lines(evaluation: Evaluation, logs_dir: Path | None) -> list[str]:
    lines = ["## Trained models", "", "| model | trained on | command | env steps | wall time | saved |",
             "|---|---|---|---|---|---|"]
    lines += [model_row(stem, cfg) for stem, cfg in evaluation.models.items()]
    records = sorted(logs_dir.glob("*.json")) if logs_dir and logs_dir.is_dir() else []
    if records:
        lines += ["", f"Training runs kept as records in `{logs_dir.name}/`:", ""]
        used = {(m.get("command"), m.get("timesteps_done")) for m in evaluation.models.values()}
        for rec in records:
            cfg = json.loads(rec.read_text(encoding="utf-8"))
            used_here = (cfg.get("command"), cfg.get("timesteps_done")) in used
            role = "the committed model's run" if used_here else "not used"
            lines.append(f"- `{rec.name}`: `{cfg.get('command', '?')}`, {cfg.get('timesteps_done', '?')} steps in "
                         f"{cfg.get('wall_time_s', 0) / 60:.1f} min ({role})")
    return lines


def policy_row(policy: str, r: dict) -> str:
    if not r["available"]:
        return f"| {policy} | - | - | - | - | - | - | unavailable: {r['reason']} |"
    notes = ["left the safe range"] if r["terminated"] else []
    if policy == "oracle" and r.get("source"):
        src = r["source"]
        notes.append(src if src.startswith("synthesised") else f"pattern `{Path(src).name}`")
    nrmsd = (f"{r['nrmsd_pct_mean']:.2f} +- {r['nrmsd_pct_sd']:.2f}" if "nrmsd_pct_mean" in r
             else f"{r['nrmsd_pct']:.2f}")
    return (f"| {policy} | {nrmsd} | {r['e_mus']:.3f} | {r['e_art_w']:.3f} | {r['mean_r_co']:.3f} | "
            f"{max(r['max_pw_q_us'], r['max_pw_h_us']):.0f} | {r['return']:.1f} | {'; '.join(notes)} |")


def scenario_lines(name: str, sc: dict) -> list[str]:
    lines = ["", f"## {name}", "", f"`{json.dumps(sc['env_kwargs'])}`", ""]
    n_seeds = max((len(r.get("nrmsd_pct_seeds", [0])) for r in sc["policies"].values()), default=1)
    if n_seeds > 1:
        lines += [f"NRMSD: mean +- s.d. over {n_seeds} draws of the sensor noise (env seeds 0-{n_seeds - 1}); "
                  "largest PW over all draws; the other columns are seed 0's.", ""]
    lines += ["| policy | NRMSD (%) | E_mus | E_art (W) | mean R_co | largest PW (us) | return | note |",
              "|---|---|---|---|---|---|---|---|"]
    lines += [policy_row(policy, r) for policy, r in sc["policies"].items()]
    return lines + [f"\n![{name}](figures/eval_{name}.png)"]


def evaluation_markdown(evaluation: Evaluation, logs_dir: Path | None = None) -> str:
    """The whole report; ``logs_dir``: training records to list beside the models (its *.json)."""
    m = evaluation.machine
    lines = ["# KneeFES-v0: controller comparison", "",
             f"Written by `{evaluation.command}` in {evaluation.wall_s / 60:.1f} min (no training; "
             f"{m.get('cpu_count', '?')} CPU cores, {m.get('torch_threads', '?')} torch thread(s)).",
             METHOD.format(range=RESIDUAL_RANGE_DEG), ""]
    lines += findings_lines(evaluation) + [""] + models_lines(evaluation, logs_dir)
    for name, sc in evaluation.scenarios.items():
        lines += scenario_lines(name, sc)
    if evaluation.curves:
        lines.append("\n![learning curves](figures/learning_curves.png)")
    return "\n".join(lines + ["", "![criteria](figures/eval_criteria.png)", ""])
