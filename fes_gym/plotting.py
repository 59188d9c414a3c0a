"""Figures of simulated (and measured) trajectories; Agg backend, no screen needed."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_simulation(result, path: str | Path, *, measured_deg=None, reference_deg=None, title: str = "") -> Path:
    """Angle, muscle forces and pulse widths against time, saved as a PNG."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax = axes[0]
    ax.plot(result.t_s, result.theta_deg, label="simulated", color="C0")
    if reference_deg is not None:
        ax.plot(result.t_s, reference_deg, "--", label="reference", color="k")
    if measured_deg is not None:
        ax.plot(result.t_s, measured_deg, ":", label="measured", color="C3")
    ax.set_ylabel("knee angle (deg)\n0 = full extension")
    ax.invert_yaxis()
    ax.legend(loc="best", fontsize=8)
    axes[1].plot(result.t_s, result.fq_n, label="quadriceps Fc", color="C1")
    axes[1].plot(result.t_s, result.fh_n, label="hamstrings Fc", color="C2")
    axes[1].set_ylabel("force (N)")
    axes[1].legend(loc="best", fontsize=8)
    axes[2].step(result.t_s, result.pw_q_us, where="post", label="quadriceps", color="C1")
    axes[2].step(result.t_s, result.pw_h_us, where="post", label="hamstrings", color="C2")
    axes[2].set_ylabel("PW (us)")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(loc="best", fontsize=8)
    fig.suptitle(title or f"{result.subject}: simulated knee-FES response")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
