"""Figures of simulated (and measured) trajectories.

Importing this module imports no matplotlib: it is imported where a figure is drawn, and the figure is
a ``matplotlib.figure.Figure`` saved directly (no pyplot), so drawing changes no backend and needs no
screen.
"""

from __future__ import annotations

import io
from pathlib import Path

from fes_gym.errors import InputError
from fes_gym.model.limits import check_range

DPI_RANGE = (1.0, 1200.0)  # a print's resolution at most: far above it a figure's pixels exhaust the memory
PALETTE_COLOURS = 256  # line figures hold a few hundred colours (antialiased edges): a palette keeps them


def palette_png(png: bytes) -> bytes:
    """A rendered PNG as an 8-bit palette PNG: the same picture at about a third of the bytes (every figure the
    project commits goes through it; the figures are opaque, so nothing is lost but colours beyond the palette's)."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        quantized = im.convert("RGB").quantize(colors=PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT,
                                               dither=Image.Dither.NONE)
    out = io.BytesIO()
    quantized.save(out, format="png", optimize=True)
    return out.getvalue()


def save_figure(fig, path, dpi: int) -> None:
    """Save a matplotlib figure: to a binary file object or a ``.png`` path as a palette PNG (``palette_png``), to
    another path in the format its suffix names (a user's ``--plot x.pdf``). A ``dpi`` outside ``DPI_RANGE``, or a
    path with no suffix (matplotlib would write another file, PATH.png), raises an InputError naming it."""
    check_range("save_figure: dpi", dpi, DPI_RANGE)
    to_file_object = hasattr(path, "write")
    suffix = "" if to_file_object else Path(path).suffix.lower()
    if not to_file_object and not suffix:
        raise InputError(f"save_figure: {path}: no suffix to name the figure's format (.png, .pdf, .svg, ...)")
    if not to_file_object and suffix != ".png":
        fig.savefig(path, dpi=dpi)
        return
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    data = palette_png(buf.getvalue())
    if to_file_object:
        path.write(data)
    else:
        Path(path).write_bytes(data)


def plot_simulation(result, path: str | Path, *, measured_deg=None, reference_deg=None, title: str = "") -> Path:
    """Angle, muscle forces and pulse widths against time and, where the fitness moved (fatigue on), the
    fitness of each muscle; saved as a PNG. ``title`` (default: the leg and the fatigue setting)."""
    import numpy as np
    from matplotlib.figure import Figure

    fatigue = bool(np.any(result.mu_q < 1.0) or np.any(result.mu_h < 1.0))
    fig = Figure(figsize=(9, 8.5 if fatigue else 7), layout="constrained")
    axes = fig.subplots(4 if fatigue else 3, 1, sharex=True)
    ax = axes[0]
    ax.plot(result.t_s, result.theta_deg, label="simulated", color="C0")
    if reference_deg is not None:
        ax.plot(result.t_s, reference_deg, "--", label="reference", color="k")
    if measured_deg is not None:
        ax.plot(result.t_s, measured_deg, ":", label="measured", color="C3")
    ax.set_ylabel("knee angle (deg)\n0 = full extension")
    ax.invert_yaxis()
    axes[1].plot(result.t_s, result.fq_n, label="quadriceps", color="C1")
    axes[1].plot(result.t_s, result.fh_n, label="hamstrings", color="C2")
    axes[1].set_ylabel("muscle force Fc (N)")
    axes[2].step(result.t_s, result.pw_q_us, where="post", label="quadriceps", color="C1")
    axes[2].step(result.t_s, result.pw_h_us, where="post", label="hamstrings", color="C2")
    axes[2].set_ylabel("PW (µs)")
    if fatigue:
        axes[3].plot(result.t_s, result.mu_q, label="quadriceps", color="C1")
        axes[3].plot(result.t_s, result.mu_h, label="hamstrings", color="C2")
        axes[3].set_ylabel("fitness μ (-)")
    axes[-1].set_xlabel("time (s)")
    for a in axes[:2]:  # beside the data, not over it (the PW and fitness panels share the forces' legend)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    fig.suptitle(title or f"{result.subject}: simulated knee-FES response, fatigue {'on' if fatigue else 'off'}")
    save_figure(fig, path, dpi=110)
    return Path(path)
