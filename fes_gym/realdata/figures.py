"""The real session's figures: one per walked trial, the session's states against the charge delivered, and the
free swings the identification found.

Each function returns a ``matplotlib.figure.Figure`` (no pyplot: no backend is chosen for the caller);
``report._figures`` writes them through the session's all-or-nothing outputs. The knee angle is drawn as
everywhere in the package: flexion positive, the y axis inverted so that the leg extends upwards. Nothing
here imports ``report`` or ``session`` (report imports this module, session imports report): the trials are
``session.TrialResult`` objects and the model labels come from the caller.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from fes_gym.identify import free_swings
from fes_gym.io import measured_samples
from fes_gym.realdata.joint import CHARGE_UNIT_MC
from fes_gym.swings import add_model, simulated_swing_deg

MODEL_COLOURS = {"forecast": "C0", "never_moving": "0.45", "no_update": "C3", "seed_remedy": "C2", "hammerstein": "C1",
                 "hammerstein_updated": "C4", "ding_updated": "C5"}  # one colour per model in every figure
# the models a trial's figure draws: (model, line style, its name in the title)
TRIAL_MODELS = (("forecast", "-", "forecast"), ("hammerstein_updated", "--", "updated Hammerstein"),
                ("ding_updated", "-.", "updated Ding"), ("never_moving", ":", "never moves"))
# the angle axis shows the measured range and the forecast's, the forecast's no further than this many measured
# ranges (at least MIN_ANGLE_RANGE_DEG) beyond it: a model far off (thousands of % NRMSD) must not flatten the
# measurement; the other models may leave the axis
ANGLE_REACH = 1.0
MIN_ANGLE_RANGE_DEG = 5.0
ANGLE_PAD_FRACTION = 0.05
NOISE_BAND_SIGMAS = 2.0  # the residual's shaded band: +- this many times the trial's measured noise floor (RMS)
NRMSD_CLIP_RATIO = 10.0  # an NRMSD this many times the median of all drawn is clipped: drawn at the axis' top
SWING_COLUMNS = 3


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f} %"


def angle_limits_deg(measured_deg: np.ndarray, forecast_deg: np.ndarray) -> tuple[float, float]:
    """(low, high) of the angle axis: the measured and the forecast range, the forecast's within ``ANGLE_REACH``
    measured ranges of the measured one; padded."""
    lo, hi = float(np.nanmin(measured_deg)), float(np.nanmax(measured_deg))
    reach = ANGLE_REACH * max(hi - lo, MIN_ANGLE_RANGE_DEG)
    lo, hi = (max(min(lo, float(np.nanmin(forecast_deg))), lo - reach),
              min(max(hi, float(np.nanmax(forecast_deg))), hi + reach))
    pad = ANGLE_PAD_FRACTION * max(hi - lo, MIN_ANGLE_RANGE_DEG)
    return lo - pad, hi + pad


def trial_figure(trial, labels: dict[str, str]) -> Figure:
    """One walked trial (``session.TrialResult``): the measured angle against the forecast, the Hammerstein model
    updated by the same rule and the leg that never moves; the PW beneath; the residual measured - forecast with
    a band of +-2 x the trial's noise floor. Angle samples that are not finite (gaps) are left out."""
    tr = trial.traces
    t = tr["t_s"]
    measured = np.ma.masked_invalid(tr["measured"])
    fig = Figure(figsize=(11, 7), layout="constrained")
    ax, ax_pw, ax_res = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.2, 1.6]})
    ax.plot(t, measured, color="k", lw=1.0, label="measured")
    lo, hi = angle_limits_deg(measured.filled(np.nan), tr["forecast"])
    drawn = [(name, style, title) for name, style, title in TRIAL_MODELS if name in tr]  # Ding: when walked
    for name, style, _ in drawn:
        leaves = bool(np.any((tr[name] < lo) | (tr[name] > hi)))
        ax.plot(t, tr[name], style, color=MODEL_COLOURS[name], lw=1.0,
                label=labels[name] + (" (leaves the axis)" if leaves else ""))
    ax.set_ylim(hi, lo)  # inverted: flexion down
    ax.set_ylabel("knee angle (deg)\n0 = full extension")
    ax.set_title(f"{trial.trial} ({trial.controller})\nNRMSD "
                 + ", ".join(f"{title} {_pct(trial.nrmsd_pct[n])}" for n, _, title in drawn),
                 fontsize=10)
    ax_pw.step(t, tr["pw_q_us"], where="post", color="C1", lw=0.8, label="quadriceps")
    ax_pw.step(t, tr["pw_h_us"], where="post", color="C2", lw=0.8, label="hamstrings")
    ax_pw.set_ylabel("PW (µs,\nas recorded)")
    ax_res.plot(t, measured - tr["forecast"], color="C0", lw=0.7, label="measured - forecast")
    ax_res.axhline(0.0, color="0.6", lw=0.5)
    noise = trial.noise_floor_deg
    if noise is None:
        ax_res.plot([], [], " ", label="noise floor not measured on this trial: no band")
    else:
        band = NOISE_BAND_SIGMAS * noise
        ax_res.axhspan(-band, band, color="0.8", lw=0,
                       label=f"±{NOISE_BAND_SIGMAS:g} × noise floor ({noise:.2f} deg RMS)")
    ax_res.set_ylabel("residual (deg)")
    ax_res.set_xlabel("time (s)")
    for a in (ax, ax_pw, ax_res):  # beside the data, never over it
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    return fig


def nrmsd_axis_top(values: list[float]) -> float | None:
    """The NRMSD axis' upper limit when some value is absurd (over ``NRMSD_CLIP_RATIO`` x the median of all):
    a tenth above the largest one that is not; None (the axis autoscales) when none is."""
    finite = np.array([v for v in values if v is not None and math.isfinite(v)], float)
    if finite.size == 0:
        return None
    kept = finite[finite <= NRMSD_CLIP_RATIO * np.median(finite)]
    return 1.1 * float(kept.max()) if kept.size < finite.size else None


def _nrmsd_panel(ax, trials, charge_mc: np.ndarray, labels: dict[str, str]) -> None:
    """NRMSD of each model per trial; an absurd value is drawn at the axis' top, with its value written there."""
    names = [n for n in labels if any(tr.nrmsd_pct.get(n) is not None for tr in trials)]
    series = {n: np.array([np.nan if tr.nrmsd_pct.get(n) is None else tr.nrmsd_pct[n] for tr in trials])
              for n in names}
    top = nrmsd_axis_top([v for y in series.values() for v in y.tolist()])
    for name in names:  # a line to a clipped value would look like data: it stops short
        drawn = series[name] if top is None else np.where(series[name] > top, np.nan, series[name])
        ax.plot(charge_mc, drawn, "o-", ms=4, lw=1.0, color=MODEL_COLOURS[name], label=labels[name])
    if top is None:
        ax.set_ylim(bottom=0.0)
        return
    ax.set_ylim(0.0, top)
    stacked: dict[int, int] = {}  # clipped values of one trial are written one above the other
    for name in names:
        for i in np.flatnonzero(series[name] > top):
            row = stacked.get(i, 0)
            stacked[i] = row + 1
            ax.plot(charge_mc[i], top, "^", ms=8, color=MODEL_COLOURS[name], clip_on=False)
            ax.annotate(f"{series[name][i]:.0f} % (off the axis)", (charge_mc[i], top), xytext=(6, -12 - 11 * row),
                        textcoords="offset points", fontsize=8, color=MODEL_COLOURS[name])


def _factor_panel(ax, trials, charge_mc: np.ndarray, refit: list[float], forecast: list[float], colour: str,
                  what: str) -> None:
    """A factor refitted on each trial and forecast from the earlier ones; hollow where the trial teaches none
    (its refit is then not carried, and the Hammerstein gain's is the forecast's)."""
    teaches = np.array([tr.teaches_capacity for tr in trials], bool)
    refit, forecast = np.asarray(refit, float), np.asarray(forecast, float)
    ax.axhline(1.0, color="0.6", lw=0.6, label="identified (factor 1)")
    ax.plot(charge_mc, forecast, "x--", color=colour, ms=7, lw=0.8, label=f"{what} forecast from the earlier trials")
    ax.plot(charge_mc[teaches], refit[teaches], "o", color=colour, ms=6, label=f"{what} refitted on the trial")
    if (~teaches).any():
        ax.plot(charge_mc[~teaches], refit[~teaches], "o", mfc="none", color=colour, ms=6,
                label="trial teaches none (too little recruitment)")


def _account_course(ax, account: dict | None, charge_mc: np.ndarray, intercept: str, slope: str, in_ln: bool,
                    colour: str) -> None:
    """The joint account's course of one state (``joint.STATES``) over the session's charge, where its chosen form
    holds that state: a factor (``in_ln``) or a value, from its intercept and slope per ``joint.CHARGE_UNIT_MC``."""
    form = (account or {}).get("chosen_form")
    if form is None or intercept not in account["forms"][form]["parameters"]:
        return
    p = account["forms"][form]["parameters"]
    if not all(isinstance(p.get(k), (int, float)) and math.isfinite(p[k]) for k in (intercept, slope)):
        raise ValueError(f"joint account's {form} form: {intercept} and {slope} must be finite numbers, got "
                         f"{p.get(intercept)!r} and {p.get(slope)!r}")
    q = np.linspace(0.0, float(charge_mc.max()), 50)
    course = p[intercept] + p[slope] * q / CHARGE_UNIT_MC
    named = any(e["fit"].get(intercept) is not None for e in account.get("named", []))
    ax.plot(q, np.exp(course) if in_ln else course, "-", color=colour, lw=2.0, alpha=0.5,
            label=f"joint account ({form} form; {'named' if named else 'not named: joint_account in session.json'})")


def session_figure(trials, labels: dict[str, str], account: dict | None = None) -> Figure:
    """Against the quadriceps charge delivered before each trial: the NRMSD of each model, the quadriceps capacity
    factor refitted and forecast (with the joint ``account``'s course, where given), the Hammerstein gain factor
    refitted and forecast, and the account's threshold course where its chosen form holds one."""
    charge_mc = np.array([tr.charge_before_mc for tr in trials], float)
    form = (account or {}).get("chosen_form")
    if form is not None and form not in account.get("forms", {}):
        raise ValueError(f"joint account: its chosen form {form!r} is not among its fitted forms")
    threshold = form is not None and "threshold_us0" in account["forms"][form]["parameters"]
    fig = Figure(figsize=(11, 11.5 if threshold else 9.5), layout="constrained")
    axes = fig.subplots(4 if threshold else 3, 1, sharex=True,
                        gridspec_kw={"height_ratios": [2.2, 1.4, 1.4] + ([1.2] if threshold else [])})
    ax_nrmsd, ax_cap, ax_gain = axes[:3]
    _nrmsd_panel(ax_nrmsd, trials, charge_mc, labels)
    ax_nrmsd.set_ylabel("NRMSD (%, Eq. 19)")
    trial_axis = ax_nrmsd.secondary_xaxis("top")  # which trial each point is, to find its own figure
    trial_axis.set_xticks(charge_mc, labels=[str(k) for k in range(1, len(trials) + 1)], fontsize=8)
    trial_axis.set_xlabel("walked trial, in time order (README's table)", fontsize=9)
    _factor_panel(ax_cap, trials, charge_mc, [tr.in_sample_capacity for tr in trials],
                  [tr.forecast_capacity for tr in trials], MODEL_COLOURS["forecast"], "capacity")
    _account_course(ax_cap, account, charge_mc, "capacity_ln0", "capacity_slope", True, MODEL_COLOURS["forecast"])
    ax_cap.set_ylabel("quadriceps capacity\n/ identified")
    _factor_panel(ax_gain, trials, charge_mc, [tr.hammerstein_in_sample_gain for tr in trials],
                  [tr.hammerstein_forecast_gain for tr in trials], MODEL_COLOURS["hammerstein_updated"], "gain")
    ax_gain.set_ylabel("Hammerstein quadriceps\ngain / identified")
    if threshold:
        _account_course(axes[3], account, charge_mc, "threshold_us0", "threshold_slope_us", False, "C0")
        axes[3].axhline(0.0, color="0.6", lw=0.6, label="identified (no shift)")
        axes[3].set_ylabel("quadriceps threshold\nshift (us)")
    axes[-1].set_xlabel("quadriceps charge delivered before the trial (mC)")
    for a in axes:
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    return fig


def reported_swings(ident, recordings: list) -> list[tuple]:
    """The free swings ``identify`` reported (``ident.extra["free_swings"]``), each with the recording it is in,
    found again on the recruitment-curve recordings (``identify`` keeps their fits, not their samples) and with
    the identified leg's fit (``swings.add_model``). Matched on (trial, start): a recording longer than
    ``identify`` analyses yields more swings than it reported, and those are left out."""
    reported = {(s["trial"], round(s["t_start_s"], 4)) for s in ident.extra.get("free_swings", [])}
    found = []
    for rec, swings in zip(recordings, free_swings(recordings)):
        found += [(s, rec) for s in add_model(swings, ident.leg) if (s.trial, round(s.t_start_s, 4)) in reported]
    return found


def _swing_panel(ax, swing, rec, leg) -> None:
    window = (rec.t_s >= swing.t_start_s) & (rec.t_s <= swing.t_end_s)
    t = rec.t_s[window] - swing.t_start_s
    measured = np.where(measured_samples(rec)[window], rec.knee_angle_deg[window], np.nan)
    # the leg's swing is about its own rest (theta0): moved onto the measured rest, it starts where the knee did
    own = (simulated_swing_deg(leg, t, swing.displacement_deg, swing.velocity_deg_s)
           - math.degrees(leg.theta0_rad) + swing.measured.rest_deg)
    ax.plot(t, measured, color="k", lw=1.0, label="measured")
    ax.plot(t, swing.measured.curve_deg(t), "--", color="C3", lw=1.0,
            label="damped sinusoid fitted (ζ: its damping ratio)")
    ax.plot(t, own, color="C0", lw=1.0, label="identified leg, same start")
    ax.invert_yaxis()
    m, model = swing.measured, swing.model
    ax.set_title(f"{Path(swing.trial).stem}, {swing.kind} at {swing.t_start_s:.1f} s\n"
                 f"measured {m.hz:.2f} Hz, ζ {m.damping_ratio:.3f}; model {model.hz:.2f} Hz, ζ "
                 f"{model.damping_ratio:.3f}", fontsize=8)
    ax.tick_params(labelsize=8)


def swings_figure(swings: list[tuple], leg) -> Figure:
    """One small panel per free swing (``reported_swings``): the measured angle from the fit's start, the damped
    sinusoid fitted to it, and the identified leg's own swing from the same start (displacement and velocity)."""
    cols = min(SWING_COLUMNS, len(swings))
    rows = -(-len(swings) // cols)
    fig = Figure(figsize=(max(3.8 * cols, 8.0), 2.7 * rows + 1.0), layout="constrained")  # room for the legend
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, (swing, rec) in zip(axes, swings):
        _swing_panel(ax, swing, rec, leg)
    for ax in axes[len(swings):]:
        ax.set_visible(False)
    fig.supylabel("knee angle (deg)", fontsize=9)
    fig.supxlabel("time from the fit's start (s)", fontsize=9)
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside upper center", ncol=3, fontsize=8)
    return fig
