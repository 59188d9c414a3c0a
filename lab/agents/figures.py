"""Figures of the controller comparison (``lab.agents.evaluation.Evaluation``): one per scenario, the criteria
of every policy and scenario, the performance profile over training seeds and legs, and the learning
curves of the trained models.

Figures are drawn on ``matplotlib.figure.Figure`` directly (no pyplot), so drawing them changes no
backend and needs no screen.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fes_gym import ENV_ID
from fes_gym.plotting import save_figure
from lab.agents.evaluation import POLICIES, Evaluation, training_setting

DPI = 100


def _new_figure(**kwargs):
    from matplotlib.figure import Figure

    return Figure(layout="constrained", **kwargs)


def scenario_title(name: str, scenario: dict) -> str:
    """Scenario name, task, leg, quadriceps Fcm, fatigue and sensor noise."""
    kw = scenario["env_kwargs"]
    fcm = f"Fcm {kw.get('fcm', 'first')}"
    if scenario.get("quadriceps_fcm_n"):
        fcm += f" ({scenario['quadriceps_fcm_n']:g} N)"
    noise = f", sensor noise {kw['obs_noise_deg']:g} deg s.d." if kw.get("obs_noise_deg") else ""
    return (f"{name}: {kw['task']} on {kw['subject']}, {fcm}, fatigue {'on' if kw.get('fatigue') else 'off'}"
            f"{noise}")


def plot_scenario(name: str, scenario: dict, trajectories: dict, path: Path) -> Path:
    """Angle and reference, the PW of each stimulated muscle and, with fatigue on, the fitness of each,
    for every policy that ran (seed 0's episode)."""
    kw = scenario["env_kwargs"]
    both = kw.get("muscles", "both") == "both"
    rows = [("theta", "knee angle (deg)\n0 = full extension"), ("pw_q_us", "quadriceps PW (µs)")]
    if both:
        rows.append(("pw_h_us", "hamstrings PW (µs)"))
    if kw.get("fatigue"):
        rows.append(("mu", "fitness μ (-)\n1 = rested"))
    fig = _new_figure(figsize=(10, 2.3 * len(rows) + 0.6))
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    first = next(iter(trajectories.values()))
    axes[0].plot(first["t_s"], first["ref_deg"], "k--", lw=1.5, label="reference")
    for policy, tr in trajectories.items():
        style = {"color": f"C{POLICIES.index(policy)}", "label": policy}
        for ax, (key, _) in zip(axes, rows):
            if key == "theta":
                ax.plot(tr["t_s"], tr["theta_deg"], **style)
            elif key == "mu":
                ax.plot(tr["t_s"], tr["mu_q"], **style)
                if both:
                    ax.plot(tr["t_s"], tr["mu_h"], ls=":", color=style["color"])
            else:
                ax.step(tr["t_s"], tr[key], where="post", **style)
    for ax, (key, label) in zip(axes, rows):
        ax.set_ylabel(label)
        if key == "mu" and both:
            ax.set_title("solid: quadriceps, dotted: hamstrings", fontsize=8, loc="left")
    axes[0].invert_yaxis()
    axes[-1].set_xlabel("time (s)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right upper", fontsize=8)
    fig.suptitle(scenario_title(name, scenario))
    save_figure(fig, path, dpi=DPI)
    return path


def plot_criteria(evaluation: Evaluation, path: Path) -> Path:
    """NRMSD (IQM over runs where there are several), E_mus and mean R_co (the first run's) of every policy in
    every scenario (no bar: policy unavailable)."""
    res = evaluation.scenarios
    names = list(res)
    keys = (("nrmsd_pct", "NRMSD, Eq. 19 (%)\nIQM over runs"), ("e_mus", "E_mus, Eq. 16 (-)"),
            ("mean_r_co", "mean R_co, Eq. 17 (-)"))
    fig = _new_figure(figsize=(13, 9))
    axes = fig.subplots(len(keys), 1, sharex=True)
    width = 0.8 / len(POLICIES)
    x = np.arange(len(names))
    for ax, (key, label) in zip(axes, keys):
        for j, policy in enumerate(POLICIES):
            entries = [res[n]["policies"].get(policy, {"available": False}) for n in names]
            vals = [e.get(f"{key}_iqm", e.get(key, math.nan)) if e["available"] else math.nan for e in entries]
            ax.bar(x + (j - len(POLICIES) / 2 + 0.5) * width, vals, width, label=policy, color=f"C{j}")
        ax.set_ylabel(label)
    axes[-1].set_xticks(x, [n.replace("_", "\n", 1) for n in names], fontsize=7)
    axes[-1].set_xlabel("scenario (task, fatigue and leg in its name; quadriceps Fcm first-identified)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=len(POLICIES), fontsize=8)
    fig.suptitle(f"{ENV_ID}: criteria per policy and scenario (no bar: policy unavailable)")
    save_figure(fig, path, dpi=DPI)
    return path


PROFILE_TAUS = np.linspace(0.0, 1.5, 151)  # NRMSD ratios to the oracle's at which the profile is drawn


def plot_performance_profile(evaluation: Evaluation, path: Path) -> Path | None:
    """The fraction of runs x legs (repetitive task with fatigue) whose NRMSD is at most tau times the
    oracle's, with its 95 % stratified-bootstrap band (``lab.agents.aggregate.performance_profiles``; None: no
    policy has scores on every leg)."""
    from lab.agents.aggregate import performance_profiles

    scores = {p: np.asarray(a["scores"]) for p, a in (evaluation.aggregates or {}).items() if "scores" in a}
    if not scores:
        return None
    profiles, bands = performance_profiles(scores, PROFILE_TAUS)
    fig = _new_figure(figsize=(8, 5))
    ax = fig.subplots()
    for policy, profile in profiles.items():
        color = f"C{POLICIES.index(policy)}" if policy in POLICIES else None
        runs, legs = scores[policy].shape
        ax.plot(PROFILE_TAUS, profile, color=color, label=f"{policy} ({runs} run(s) x {legs} legs)")
        ax.fill_between(PROFILE_TAUS, bands[policy][0], bands[policy][1], color=color, alpha=0.2, lw=0)
    ax.axvline(0.5, color="k", ls=":", lw=1)
    ax.set_xlabel("τ: NRMSD over the open-loop oracle's (-)")
    ax.set_ylabel("fraction of runs x legs with ratio <= τ (-)")
    ax.set_title("Performance profile: repetitive task with fatigue, five legs\n"
                 "(band: 95 % stratified-bootstrap interval over training seeds; dotted: the 0.5 x target)",
                 fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    save_figure(fig, path, dpi=DPI)
    return path


def plot_learning_curves(evaluation: Evaluation, path: Path) -> Path | None:
    """Periodic-evaluation return against env steps of every model with a progress CSV (None: no model has)."""
    if not evaluation.curves:
        return None
    fig = _new_figure(figsize=(10, 6))
    ax = fig.subplots()
    for stem, (x, y) in evaluation.curves.items():
        ax.plot(x, y, marker=".", label=f"{stem}: {training_setting(evaluation.models.get(stem, {}))}")
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set_xlabel("env steps (-)")
    ax.set_ylabel("evaluation return (-)\nminus the training reward's cost")
    ax.set_title("Learning curves: deterministic evaluation episodes during training\n"
                 "(task, legs, Fcm and fatigue of each model in its label)", fontsize=10)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=7)
    save_figure(fig, path, dpi=DPI)
    return path


def draw_evaluation(evaluation: Evaluation, fig_dir: Path) -> list[Path]:
    """Every figure of the comparison into ``fig_dir`` (eval_<scenario>.png, eval_criteria.png,
    performance_profile.png, learning_curves.png)."""
    out = [plot_scenario(name, evaluation.scenarios[name], traj, fig_dir / f"eval_{name}.png")
           for name, traj in evaluation.trajectories.items() if traj]
    out.append(plot_criteria(evaluation, fig_dir / "eval_criteria.png"))
    extra = [plot_performance_profile(evaluation, fig_dir / "performance_profile.png"),
             plot_learning_curves(evaluation, fig_dir / "learning_curves.png")]
    return out + [p for p in extra if p]
