"""``results/evaluation.md`` rendered from an ``lab.agents.evaluation.Evaluation`` (nothing here measures or judges)."""

from __future__ import annotations

import json
from pathlib import Path

from agents.residual import RESIDUAL_RANGE_DEG
from lab.agents.evaluation import Evaluation, training_setting
from lab.findings import holds_text, measured_text

# how each measured quantity of a finding is written: label, format, unit
MEASURED_FORMAT = {
    "nrmsd_pct": ("NRMSD", ".2f", " %"), "oracle_nrmsd_pct": ("oracle's NRMSD", ".2f", " %"),
    "ratio": ("ratio", ".2f", ""), "ratio_iqm": ("ratio (IQM)", ".2f", ""), "ratio_ci95": ("95 % interval", ".2f", ""),
    "training_seeds": ("training seeds", "d", ""), "e_mus": ("E_mus", ".3f", ""),
    "oracle_e_mus": ("oracle's E_mus", ".3f", ""),
    "e_mus_ratio": ("E_mus ratio", ".2f", " x"), "train_min": ("trained", ".1f", " min"),
    "train_steps": ("env steps", "", ""),
}

METHOD = """One deterministic episode per policy, training seed and scenario, in the same environment (criteria over the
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
reduced-system pattern synthesised for the episode's leg, as the oracle's is. PPO-int is PPO trained from
scratch with no oracle plan, the tracking error and its running integral added to its observation
(`agents.wrappers.IntegralFeedbackPW`: a leg-dependent bias is what a snapshot observation cannot see,
`docs/experiments/plain_sac.md`). A learned controller is
every training seed of its model (`<stem>_seed{{K}}.zip`, the same train.py command with `--seed K`;
commands and wall times under Trained models), each run on every episode; its NRMSD is the interquartile
mean (IQM) over those runs, and its NRMSD over the oracle's (the ratio) has a 95 % stratified-bootstrap
interval (`lab/agents/aggregate.py`, the `rliable` library: runs resampled within each leg, 2000 resamples,
percentile interval); no single run is a headline. The targets judge the aggregate. Largest PW is over both
muscles and all runs."""


def findings_lines(evaluation: Evaluation) -> list[str]:
    lines = ["## Targets", "", "| judged | target | verdict | measured |", "|---|---|---|---|"]
    lines += [f"| {f.name} | {f.target} | {holds_text(f)} | {measured_text(f, MEASURED_FORMAT)} |"
              for f in evaluation.findings]
    bench = evaluation.env_bench
    if bench:
        lines += ["", f"Environment throughput (one env, random actions, this run's machine): "
                      f"{bench['steps_per_s']:,.0f} steps/s (target >= 10,000)."]
    return lines


def chain_of(cfg: dict) -> list[dict]:
    """The runs a model was trained in, first to last: one for a run from scratch, more for ``--init-from``."""
    runs, prev = [cfg], cfg.get("init_from")
    while prev:
        runs.insert(0, prev)
        prev = prev.get("init_from")
    return runs


def model_row(stem: str, cfg: dict) -> str:
    be = cfg.get("best_eval")
    best = (f" (at {be['timesteps']:,} steps, training-reward return {be['return']:.2f})"
            if be and cfg.get("saved", "").startswith("best") else "")
    runs = chain_of(cfg)  # a continued run: every command, step count and wall time of its chain, and the sums
    command = ", then ".join(f"`{run.get('command', '?')}`" for run in runs)
    steps = " + ".join(f"{run.get('timesteps_done', '?')}" for run in runs)
    minutes = [(run.get("wall_time_s") or 0) / 60 for run in runs]
    wall = " + ".join(f"{m:.1f}" for m in minutes)
    if len(runs) > 1:
        steps += f" = {sum(int(run.get('timesteps_done') or 0) for run in runs)}"
        wall += f" = {sum(minutes):.1f}"
    wall += " min"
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


def _nrmsd_cells(r: dict) -> str:
    """The NRMSD cell (IQM over runs, mean +- s.d. over noise draws, or the one episode's) and the ratio's."""
    if "nrmsd_pct_iqm" in r:
        nrmsd = f"{r['nrmsd_pct_iqm']:.2f} (IQM of {len(r.get('nrmsd_pct_seeds', [0]))})"
    elif "nrmsd_pct_mean" in r:
        nrmsd = f"{r['nrmsd_pct_mean']:.2f} +- {r['nrmsd_pct_sd']:.2f}"
    else:
        nrmsd = f"{r['nrmsd_pct']:.2f}"
    ratio = f"{r['ratio_iqm']:.2f} [{r['ratio_ci95'][0]:.2f}, {r['ratio_ci95'][1]:.2f}]" if "ratio_iqm" in r else "-"
    return f"{nrmsd} | {ratio}"


def policy_row(policy: str, r: dict) -> str:
    if not r["available"]:
        return f"| {policy} | - | - | - | - | - | - | - | unavailable: {r['reason']} |"
    notes = ["left the safe range"] if r["terminated"] else []
    if policy == "oracle" and r.get("source"):
        src = r["source"]
        notes.append(src if src.startswith("synthesised") else f"pattern `{Path(src).name}`")
    if r.get("model_seeds"):
        notes.append(f"training seeds {', '.join(map(str, r['model_seeds']))}")
    return (f"| {policy} | {_nrmsd_cells(r)} | {r['e_mus']:.3f} | {r['e_art_w']:.3f} | {r['mean_r_co']:.3f} | "
            f"{max(r['max_pw_q_us'], r['max_pw_h_us']):.0f} | {r['return']:.1f} | {'; '.join(notes)} |")


def scenario_lines(name: str, sc: dict) -> list[str]:
    lines = ["", f"## {name}", "", f"`{json.dumps(sc['env_kwargs'])}`", ""]
    n_draws = max((len(r.get("nrmsd_pct_seeds", [0])) for r in sc["policies"].values() if r["available"]), default=1)
    if n_draws > 1:
        lines += [f"NRMSD: mean +- s.d. over {n_draws} draws of the sensor noise (env seeds 0-{n_draws - 1}); a "
                  "learned controller's training seeds share the draws (each seed the first 20 / seeds of them), its "
                  "NRMSD the IQM over seeds x draws; largest PW over all runs; the other columns are the first run's.",
                  ""]
    lines += ["| policy | NRMSD (%) | NRMSD / oracle's: IQM [95 % interval] | E_mus | E_art (W) | mean R_co | "
              "largest PW (us) | return | note |", "|---|---|---|---|---|---|---|---|---|"]
    lines += [policy_row(policy, r) for policy, r in sc["policies"].items()]
    return lines + [f"\n![{name}](figures/eval_{name}.png)"]


def aggregate_lines(evaluation: Evaluation) -> list[str]:
    """The five legs pooled: IQM of the ratio with its interval and the probabilities of improvement."""
    pooled = evaluation.aggregates or {}
    if not pooled:
        return []
    lines = ["## Over training seeds and legs", "",
             "Repetitive task with fatigue, the five legs pooled: NRMSD over the open-loop oracle's per run (training "
             "seed) and leg; IQM over runs x legs with its 95 % stratified-bootstrap interval (runs resampled within "
             "each leg); P(better than X): the probability that a run has a lower ratio than a run of X on the same "
             "leg, averaged over the legs (rliable's probability of improvement; 0.5: no difference). Oracle, MPC "
             "and PID are deterministic: one run per leg.", "",
             "| controller | runs x legs | NRMSD / oracle's: IQM [95 % interval] | P(better than the oracle) | "
             "P(better than MPC) |", "|---|---|---|---|---|"]
    for policy, a in pooled.items():
        if "reason" in a:
            lines.append(f"| {policy} | - | unavailable: {a['reason']} | - | - |")
            continue
        p = a["probability_of_improvement"]
        cells = [f"{p[k]:.2f}" if k in p else "-" for k in ("oracle", "MPC")]
        lines.append(f"| {policy} | {a['runs']} x {a['legs']} | {a['ratio_iqm']:.2f} [{a['ratio_ci95'][0]:.2f}, "
                     f"{a['ratio_ci95'][1]:.2f}] | {cells[0]} | {cells[1]} |")
    return lines + ["", "![performance profile](figures/performance_profile.png)", ""]


def evaluation_markdown(evaluation: Evaluation, logs_dir: Path | None = None) -> str:
    """The whole report; ``logs_dir``: training records to list beside the models (its *.json)."""
    m = evaluation.machine
    lines = ["# KneeFES-v0: controller comparison", "",
             f"Written by `{evaluation.command}` in {evaluation.wall_s / 60:.1f} min (no training; "
             f"{m.get('cpu_count', '?')} CPU cores, {m.get('torch_threads', '?')} torch thread(s)).",
             METHOD.format(range=RESIDUAL_RANGE_DEG), ""]
    lines += findings_lines(evaluation) + [""] + aggregate_lines(evaluation) + models_lines(evaluation, logs_dir)
    for name, sc in evaluation.scenarios.items():
        lines += scenario_lines(name, sc)
    if evaluation.curves:
        lines.append("\n![learning curves](figures/learning_curves.png)")
    return "\n".join(lines + ["", "![criteria](figures/eval_criteria.png)", ""])
