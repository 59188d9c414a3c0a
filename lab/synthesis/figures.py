"""Figures of the synthesis study (``lab.synthesis.study.SynthesisStudy``): the seed's Figs. 3-5 on
S6L and the MPC under fatigue.

Figures are drawn on ``matplotlib.figure.Figure`` directly (no pyplot), so drawing them changes no
backend and needs no screen. Every title names the leg, its quadriceps Fcm and the fatigue setting.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fes_gym import criteria
from fes_gym.plotting import save_figure
from fes_gym.subjects import load_subject
from lab.synthesis.study import COMPLETE_SYSTEM_LEG, SynthesisStudy

DPI = 110
STRATEGY_RUNS = ("strategy1_w1", "strategy2_w1", "strategy3")
STRATEGY_TITLES = ("Synthesis 1 (quintic)", "Synthesis 2 (Eq. 12 reference)", "Synthesis 3 (Eqs. 13-14)")


def _new_figure(**kwargs):
    from matplotlib.figure import Figure

    return Figure(layout="constrained", **kwargs)


def leg_title(name: str, fcm: str = "first", fatigue: bool = False) -> str:
    """'S6L, Fcm first (270 N), fatigue off'."""
    leg = load_subject(name, fcm)
    return f"{leg.name}, Fcm {fcm} ({leg.quadriceps.fcm_n:g} N), fatigue {'on' if fatigue else 'off'}"


def _legend_right(ax, *handles_labels) -> None:
    """The legend beside ``ax``, outside the data (``handles_labels``: another axes' handles and labels)."""
    ax.legend(*handles_labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, borderaxespad=0.0)


def fig3(study: SynthesisStudy, path: Path) -> Path:
    """PW, muscle torques and knee angle of strategies 1-3 (cf. seed Fig. 3)."""
    fig = _new_figure(figsize=(13, 8))
    ax = fig.subplots(3, 3, sharex=True)
    for c, (k, title) in enumerate(zip(STRATEGY_RUNS, STRATEGY_TITLES)):
        r, s = study.runs[k], study.sims[k]
        ts = np.arange(len(r.pw_q_us) + 1) * r.sample_s
        ax[0, c].step(ts, np.append(r.pw_q_us, r.pw_q_us[-1]), where="post", label="quadriceps")
        ax[0, c].step(ts, np.append(r.pw_h_us, r.pw_h_us[-1]), where="post", label="hamstrings")
        ax[0, c].set_title(title)
        ax[1, c].plot(s.t_s, s.tq_nm, label="Tq")
        ax[1, c].plot(s.t_s, s.th_nm, label="Th")
        ax[2, c].plot(s.t_s, s.theta_deg, label="simulated")
        if r.reference_deg is not None:
            ax[2, c].plot(s.t_s, r.reference_deg, "k--", label="reference")
        ax[2, c].set_xlabel("time (s)")
    for row, label in enumerate(("PW (µs)", "muscle torque (N m)", "knee angle (deg)")):
        ax[row, 0].set_ylabel(label)
        # the first column has every line of its row (strategy 3 has no reference)
        _legend_right(ax[row, 2], *ax[row, 0].get_legend_handles_labels())
    fig.suptitle(f"{leg_title(COMPLETE_SYSTEM_LEG)}: complete system, the three strategies (cf. seed Fig. 3)")
    save_figure(fig, path, dpi=DPI)
    return path


def fig4(study: SynthesisStudy, path: Path) -> Path:
    """Co-contraction rate and tracking error of strategy 1 with both weightings (cf. seed Fig. 4)."""
    fig = _new_figure(figsize=(12, 4.2))
    ax = fig.subplots(1, 2)
    for k, lab in (("strategy1_w1", "weighting1"), ("strategy1_w2", "weighting2")):
        s, r = study.sims[k], study.runs[k]
        ax[0].plot(s.t_s, 100 * criteria.r_co(s.tq_nm, s.th_nm), label=lab)
        ax[1].plot(s.t_s, s.theta_deg - r.reference_deg, label=lab)
    ax[0].set_ylabel("co-contraction rate R_co, Eq. 17 (%)")
    ax[1].set_ylabel("tracking error: angle - reference (deg)")
    for a in ax:
        a.set_xlabel("time (s)")
    _legend_right(ax[1])
    fig.suptitle(f"{leg_title(COMPLETE_SYSTEM_LEG)}: weight coefficient effects, strategy 1 (cf. seed Fig. 4)")
    save_figure(fig, path, dpi=DPI)
    return path


def fig5(study: SynthesisStudy, path: Path) -> Path:
    """Co-contraction rate over time and the energetic criteria of strategies 1-3 (cf. seed Fig. 5)."""
    fig = _new_figure(figsize=(12, 4.2))
    ax = fig.subplots(1, 2)
    for i, k in enumerate(STRATEGY_RUNS):
        s = study.sims[k]
        ax[0].plot(s.t_s, 100 * criteria.r_co(s.tq_nm, s.th_nm), label=f"Synthesis {i + 1}")
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("co-contraction rate R_co, Eq. 17 (%)")
    for j, crit in enumerate(("e_art_w", "e_mus")):
        vals = np.array([study.complete[k][crit] for k in STRATEGY_RUNS])
        for i, v in enumerate(100 * vals / vals.max()):
            ax[1].bar(j * 4 + i, v, color=f"C{i}", label=f"Synthesis {i + 1}" if j == 0 else None)
    ax[1].set_xticks([1, 5], ["E_art (Eq. 15)", "E_mus (Eq. 16)"])
    ax[1].set_xlabel("criterion")
    ax[1].set_ylabel("criterion / the largest of the three (%)")
    _legend_right(ax[1])
    fig.suptitle(f"{leg_title(COMPLETE_SYSTEM_LEG)}: comparison of the three strategies (cf. seed Fig. 5)")
    save_figure(fig, path, dpi=DPI)
    return path


def fig_mpc(study: SynthesisStudy, path: Path) -> Path:
    """Per leg and plant Fcm: knee angle under the open-loop pattern and the MPC, and the quadriceps
    fitness of each (fatigue on)."""
    keys = list(study.mpc_traces)
    fig = _new_figure(figsize=(13, 2.3 * len(keys) + 0.8))
    ax = fig.subplots(len(keys), 2, sharex=True, squeeze=False, width_ratios=(3, 1))
    for row, key in zip(ax, keys):
        ol, mpc, _ = study.mpc_traces[key]
        row[0].plot(ol.t_s, ol.reference_deg, "k--", lw=1, label="reference")
        row[0].plot(ol.t_s, ol.theta_deg, color="C0", label=f"open loop (NRMSD {ol.nrmsd_pct:.1f} %)")
        row[0].plot(mpc.t_s, mpc.theta_deg, color="C1", label=f"MPC (NRMSD {mpc.nrmsd_pct:.1f} %)")
        row[0].invert_yaxis()
        row[0].set_ylabel("knee angle (deg)")
        row[0].set_title(f"plant {leg_title(key[0], key[1], fatigue=True)}", fontsize=9, loc="left")
        row[1].plot(ol.t_s, ol.mu_q, color="C0")
        row[1].plot(mpc.t_s, mpc.mu_q, color="C1")
        row[1].set_ylabel("quadriceps fitness μ (-)")
        _legend_right(row[1], *row[0].get_legend_handles_labels())  # one legend for both panels (same colours)
    for a in ax[-1]:
        a.set_xlabel("time (s)")
    fig.suptitle("Repetitive task, fatigue on: open-loop pattern vs MPC (model: the first-identified leg)")
    save_figure(fig, path, dpi=DPI)
    return path


def draw_study(study: SynthesisStudy, out: Path) -> list[Path]:
    """Every figure of the study into ``out``."""
    return [fig3(study, out / "fig3_strategies.png"), fig4(study, out / "fig4_weighting.png"),
            fig5(study, out / "fig5_criteria.png"), fig_mpc(study, out / "fig_mpc.png")]
