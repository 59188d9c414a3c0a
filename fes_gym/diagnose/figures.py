"""The diagnosis' figures: one recording's diagnosis, and the benchmark's answers against the truth.

Drawn on ``matplotlib.figure.Figure`` (no pyplot): no backend is chosen for the caller, and nothing of
matplotlib is imported until a figure is drawn.
"""

from __future__ import annotations

import numpy as np

from fes_gym.diagnose.results import Diagnosis
from fes_gym.plotting import save_figure

MAX_DRAWN_SAMPLES = 20_000  # a longer series (over 200 s at 100 Hz) is drawn as its envelope: each of ...
ENVELOPE_BINS = 4_000  # ... this many bins as its lowest and highest sample (the figure is 1,000 px wide)


def _drawn(t_s: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The samples of a series that are drawn: all of a short one; of a long one (an hour holds 360,000), each
    bin's lowest and highest in time order, which look the same at the figure's width for a fraction of the
    memory and time."""
    y = np.asarray(y, float)
    if y.size <= MAX_DRAWN_SAMPLES:
        return t_s, y
    k = -(-y.size // ENVELOPE_BINS)
    full = y.size // k * k
    bins = y[:full].reshape(-1, k)
    lo, hi = bins.argmin(axis=1), bins.argmax(axis=1)
    start = np.arange(bins.shape[0]) * k
    idx = np.concatenate([np.column_stack([start + np.minimum(lo, hi), start + np.maximum(lo, hi)]).ravel(),
                          np.arange(full, y.size)])
    return t_s[idx], y[idx]


def diagnosis_figure(d: Diagnosis, path) -> None:
    """Measured, nominal and corrected angle; both residuals with the windows and the noise floor; the PW."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 8))
    axes = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
    t = d.t_s
    ax = axes[0]
    ax.plot(*_drawn(t, d.measured_deg), color="k", lw=0.8, label="measured")
    ax.plot(*_drawn(t, d.nominal_deg), color="C0", lw=1.0, label="nominal model")
    ax.plot(*_drawn(t, d.corrected_deg), "--", color="C3", lw=1.0,
            label=f"corrected ({'+'.join(e.effect for e in d.effects)})")
    found = d.discovered.theta_deg if d.discovered is not None else None  # over the part analysed (a long
    # recording's first part)
    if found is not None:
        ax.plot(*_drawn(t[:found.size], found), ":", color="C2", lw=1.2, label="with the discovered torque")
    ax.axvline(t[d.n_fit], color="grey", ls=":", lw=1)
    ax.text(t[d.n_fit], ax.get_ylim()[0], " held out", va="bottom", fontsize=8, color="grey")
    ax.set_ylabel("knee angle (deg)\n0 = full extension")
    ax.invert_yaxis()
    ax.legend(fontsize=8, loc="best")
    ax = axes[1]
    ax.plot(*_drawn(t, d.measured_deg - d.nominal_deg), color="C0", lw=0.7, label="measured - nominal")
    ax.plot(*_drawn(t, d.measured_deg - d.corrected_deg), color="C3", lw=0.7, label="measured - corrected")
    if found is not None:
        ax.plot(*_drawn(t[:found.size], d.measured_deg[:found.size] - found), color="C2", lw=0.7,
                label="measured - with discovered")
    for a, b in d.windows:
        ax.axvspan(a, b, color="C1", alpha=0.2, lw=0)
    n = d.noise.rms_deg
    ax.axhline(n, color="grey", lw=0.6, ls="--")
    ax.axhline(-n, color="grey", lw=0.6, ls="--", label=f"noise floor +-{n:.2f} deg")
    ax.set_ylabel("residual (deg)\nwindows shaded")
    ax.legend(fontsize=8, loc="best")
    axes[2].step(*_drawn(t, d.pw_q_us), where="post", color="C1", lw=0.8, label="quadriceps")
    if d.pw_h_us is not None and (d.pw_h_us > 0).any():
        axes[2].step(*_drawn(t, d.pw_h_us), where="post", color="C2", lw=0.8, label="hamstrings")
        axes[2].legend(fontsize=8, loc="upper right")
    axes[2].set_ylabel("PW (µs)")
    axes[2].set_xlabel("time (s)")
    more = " + unexplained structure" if d.unexplained else ""
    fig.suptitle(f"{d.subject} (quadriceps Fcm: {d.fcm}): {d.effect}{more}")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def benchmark_figure(rows: list[dict], labels: list[str], units: dict[str, str], path) -> None:
    """Left: the confusion matrix of single effects and ``none`` (rows truth, columns answer). Right: each
    fitted size against its truth, one panel per effect that has sizes."""
    import numpy as np
    from matplotlib.figure import Figure

    sized = [e for e in units if any(s["effect"] == e for r in rows for s in r["sizes"])]
    ncol = 1 + max(1, (len(sized) + 1) // 2)
    fig = Figure(figsize=(4.0 * ncol, 7.5))
    grid = fig.add_gridspec(2, ncol)
    ax = fig.add_subplot(grid[:, 0])
    singles = [r for r in rows if len(r["truth"]) == 1]
    m = np.array([[sum(r["effect"] == a for r in singles if r["truth"][0] == t) for a in labels] for t in labels])
    ax.imshow(m, cmap="Blues")
    for i, j in zip(*np.nonzero(m)):
        ax.text(j, i, str(m[i, j]), ha="center", va="center", fontsize=8, color="k" if m[i, j] < m.max() / 2 else "w")
    ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    ax.set_xlabel("answered")
    ax.set_ylabel("truth")
    ax.set_title("single effects and none (cases)")
    for k, effect in enumerate(sized):
        ax = fig.add_subplot(grid[k % 2, 1 + k // 2])
        pts = np.array([(s["true"], s["fitted"]) for r in rows for s in r["sizes"] if s["effect"] == effect])
        lo, hi = float(pts.min()), float(pts.max())
        ax.plot([lo, hi], [lo, hi], color="grey", lw=0.6, label="fitted = true")
        ax.plot(pts[:, 0], pts[:, 1], "o", ms=4, color="C0", label="case")
        ax.set_title(effect, fontsize=9)
        ax.set_xlabel(f"true: {units[effect]}", fontsize=8)
        ax.set_ylabel("fitted", fontsize=8)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Diagnosis benchmark: answers and fitted sizes against the concealed truth (all five legs)")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
