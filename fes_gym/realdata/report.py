"""The session report: session.json, identify.json, README.md and figures, each written whole or not at all."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fes_gym.cli.common import Outputs  # noqa: E402
from fes_gym.io import json_text
from fes_gym.plotting import save_figure
from fes_gym.realdata import figures
from fes_gym.realdata.accounts import interval_text, one_account
from fes_gym.realdata.spread import spread_md
from fes_gym.swings import SWING_KEYS, comparable

LABELS = {"forecast": "forecast (model in force)", "never_moving": "leg that never moves",
          "no_update": "identified leg, no update", "seed_remedy": "seed's remedy (Fcm of the previous trial)",
          "hammerstein": "Hammerstein (never updated)",
          "hammerstein_updated": "Hammerstein updated by the forecast's rule",
          "ding_updated": "Ding's muscle model updated by the forecast's rule"}
# the muscle models compared, each identified on the same trials and updated by the same rule: name -> column
MUSCLE_MODEL_COLUMNS = {"huxley (the paper's)": "forecast", "ding": "ding_updated",
                        "hammerstein (black box)": "hammerstein_updated"}
CLEAR_WIN_RATIO = 1.1  # a model whose median is within a tenth of the best's is no clear loser (one session's spread)
BEATS_RATIO = 0.85  # the forecast earns its keep when its median NRMSD ratio to the updated Hammerstein is at most this
# issue 32's targets for one session
IDENT_TARGET_PCT = 4.0
FORECAST_TARGET_PCT = 10.0
SWING_TOLERANCE = 0.10
TREND_EXPONENT_GAP = 0.05  # measured and model swings change alike with amplitude within this exponent (plausible)
SESSION_S_PER_TRIAL = 300.0 / 16


def write_output(outputs: Outputs, path: Path, text: str | None = None, figure=None) -> None:
    """Into the temporary file ``outputs`` reserves (the outputs appear whole when the command succeeds): the text,
    or the figure, then closed."""
    tmp = outputs.file(path, "--out")
    if figure is not None:
        save_figure(figure, tmp, dpi=90)
        plt.close(figure)
    else:
        tmp.write_text(text, encoding="utf-8")


def median_known(values) -> float | None:
    """The median of the values that are not None (None if none is)."""
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


def _median(rows: list[dict], key: str) -> float | None:
    return median_known(r[key] for r in rows)


def against_updated_hammerstein(rows: list[dict]) -> dict:
    """Whether the physiological forecast beats the Hammerstein model updated by the same rule: the median over
    the walked trials of the ratio of their NRMSD (target <= BEATS_RATIO), and that said in words."""
    ratios = [r["forecast_nrmsd_pct"] / r["hammerstein_updated_nrmsd_pct"] for r in rows
              if r["forecast_nrmsd_pct"] is not None and r["hammerstein_updated_nrmsd_pct"]]
    ratio = float(np.median(ratios)) if ratios else None
    beats = ratio is not None and ratio <= BEATS_RATIO
    if ratio is None:
        words = "no walked trial compares the forecast with the updated Hammerstein model"
    elif beats:
        words = (f"the physiological forecast beats the Hammerstein model updated by the same rule: median NRMSD "
                 f"ratio {ratio:.2f} (target <= {BEATS_RATIO:g})")
    else:
        words = (f"the physiological forecast does NOT beat the Hammerstein model updated by the same rule on this "
                 f"session: median NRMSD ratio {ratio:.2f} (target <= {BEATS_RATIO:g}); here the forecast's gain "
                 "comes from its update rule, not from the physiological model")
    return {"median_ratio": None if ratio is None else round(ratio, 3), "target": BEATS_RATIO, "beats": beats,
            "words": words}


def muscle_models(rows: list[dict]) -> dict:
    """Which model forecasts this session best, each identified on the same trials and updated by the same rule:
    per model its median NRMSD over the walked trials and on how many trials it is the best of them; the best by
    median (None where a model was not walked)."""
    cols = {name: col for name, col in MUSCLE_MODEL_COLUMNS.items() if any(r[f"{col}_nrmsd_pct"] is not None
                                                                          for r in rows)}
    wins = dict.fromkeys(cols, 0)
    for r in rows:
        known = {n: r[f"{c}_nrmsd_pct"] for n, c in cols.items() if r[f"{c}_nrmsd_pct"] is not None}
        if len(known) == len(cols):
            wins[min(known, key=known.get)] += 1
    med = {n: _median(rows, f"{c}_nrmsd_pct") for n, c in cols.items()}
    ranked = sorted((n for n in med if med[n] is not None), key=med.get)
    margin = med[ranked[1]] / med[ranked[0]] if len(ranked) > 1 and med[ranked[0]] > 0 else None
    return {"median_nrmsd_pct": {n: None if v is None else round(v, 2) for n, v in med.items()},
            "best_on_trials": wins, "best": ranked[0] if ranked else None,
            "runner_up_over_best": None if margin is None else round(margin, 3)}


def summary(rows: list[dict], skipped: list[dict] | None = None) -> dict:
    """Medians over the walked trials (the skipped ones are in none of them), and where the physiological
    forecast loses."""
    keys = [k for k in rows[0] if k.endswith("_nrmsd_pct")]
    med = {k: _median(rows, k) for k in keys}
    loses = {other: [r["trial"] for r in rows if r[f"{other}_nrmsd_pct"] is not None
                     and r[f"{other}_nrmsd_pct"] < r["forecast_nrmsd_pct"]]
             for other in ("never_moving", "seed_remedy", "hammerstein", "hammerstein_updated", "ding_updated",
                           "no_update")}
    named = _named(rows)
    rises = [r["trial"] for r in named if r["heldout_corrected_nrmsd_pct"] > r["heldout_nominal_nrmsd_pct"]]
    return {"median": med, "forecast_loses_to": loses, "against_updated_hammerstein": against_updated_hammerstein(rows),
            "muscle_models": muscle_models(rows),
            "walked": len(rows), "skipped": len(skipped or []), "trials_with_effects": len(named),
            "trials_with_physics": sum(r["effects"][0]["effect"] != "none" for r in rows),
            "heldout_rises_where_named": rises, "unexplained": [r["trial"] for r in rows if r["unexplained"]]}


def _named(rows: list[dict]) -> list[dict]:
    """The trials where the diagnosis names any effect (physics or measurement)."""
    return [r for r in rows if any(e["effect"] != "none" for e in r["effects"])]


def _figures(session: dict, out: Path, outputs: Outputs) -> list[str]:
    """The figures (``fes_gym.realdata.figures``) written through ``outputs``: one per walked trial in ``trials/``,
    ``session.png``, and ``swings.png`` where the identification found free swings; their names under ``out``."""
    outputs.folder(out / "trials", "--out")
    names = []
    for trial in session["trials"]:
        names.append(f"trials/{trial.trial}.png")
        write_output(outputs, out / names[-1], figure=figures.trial_figure(trial, LABELS))
    write_output(outputs, out / "session.png", figure=figures.session_figure(session["trials"], LABELS,
                                                                               session.get("joint_account")))
    names.append("session.png")
    swings = figures.reported_swings(session["ident"], session["rc"])
    if swings:
        write_output(outputs, out / "swings.png", figure=figures.swings_figure(swings, session["ident"].leg))
        names.append("swings.png")
    return names


FIGURE_TEXT = {"trials": "one per walked trial: the measured angle against the forecast, the Hammerstein model "
                         "updated by the same rule and the leg that never moves; the PW; the residual against "
                         "twice the trial's noise floor",
               "session.png": "against the quadriceps charge delivered before each trial: each model's NRMSD, the "
                              "quadriceps capacity and the Hammerstein gain, refitted and forecast; the joint "
                              "account's courses",
               "swings.png": "each free swing of the recruitment curves: measured, the damped sinusoid fitted, and "
                             "the identified leg's own swing from the same start"}


def figures_md(names: list[str]) -> str:
    """The README's line on the figures ``_figures`` wrote."""
    per_trial = [n for n in names if n.startswith("trials/")]
    parts = [f"`trials/<trial>.png` ({len(per_trial)}, {FIGURE_TEXT['trials']})"] if per_trial else []
    parts += [f"`{n}` ({FIGURE_TEXT[n]})" for n in names if n in FIGURE_TEXT]
    return "Figures: " + "; ".join(parts) + "."


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.1f}"


def _fmt_ratio(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def _withdrawn_text(row: dict) -> str:
    """What was withdrawn from a trial for the session: its held-out corrected figure still holds it."""
    gone = [w["effect"] for w in row.get("withdrawn", [])]
    return f" ({', '.join(gone)} withdrawn for the session)" if gone else ""


def _effects_text(effects: list[dict]) -> str:
    parts = []
    for e in effects:
        if e["effect"] == "none":
            continue
        size = ", ".join(f"{k} {v:g}" for k, v in list(e["parameters"].items())[:3])
        muscle = f" ({e['muscle']})" if "muscle" in e else ""
        parts.append(f"{e['effect']}{muscle}: {size}")
    return "; ".join(parts) or "none"


def _per_trial(nrmsd_pct: dict[str, float]) -> str:
    return ", ".join(f"{Path(k).stem} {v:.2f} %" for k, v in nrmsd_pct.items())


def _identification_md(ident, ham, ding=None) -> list[str]:
    ding_text = ("" if ding is None else f" Ding's muscle model (`fes_gym.model.muscles.ding`, `identify_ding.json`) "
                 f"on the same trials: {ding.nrmsd_pct:.2f} %; per trial {_per_trial(ding.per_recording_nrmsd_pct)}.")
    lines = [f"Identified on {', '.join(Path(p).name for p in ident.recordings)} (template {ident.template}, "
             f"`fes_gym.identify`): NRMSD {ident.nrmsd_pct:.2f} % over all; per trial "
             f"{_per_trial(ident.per_recording_nrmsd_pct)}. The Hammerstein model (`fes_gym.hammerstein`) on the "
             f"same trials: {ham.nrmsd_pct:.2f} %; per trial {_per_trial(ham.per_recording_nrmsd_pct)}.{ding_text} "
             "Parameters of the paper's model (`identify.json` has the correlations):", "",
             "| parameter | value | 95 % interval | held? |", "|---|---|---|---|"]
    for name, value in ident.values.items():
        ci = ident.ci95.get(name)
        ci_text = f"[{ci[0]:.4g}, {ci[1]:.4g}]" if ci else "—"
        lines.append(f"| {name} ({ident.units[name]}) | {value:.4g} | {ci_text} | {ident.fixed.get(name, '')} |")
    return lines + [""] + swings_md(ident.extra.get("free_swings", []), ident.extra.get("free_swings_amplitude_trend"))


def swings_md(swings: list[dict], trend: dict | None) -> list[str]:
    """The free swings of the identification's trials, measured and as the identified leg swings them, and how the
    measured ones change with their amplitude (``swings.amplitude_trend``)."""
    if not swings:
        return ["No free swing was found in the identification's trials."]
    lines = ["Free swings of those trials (each release after a burst; `identify.json` `free_swings`): measured, and "
             "the identified leg swinging from the same start.", "",
             "| trial | start (s) | amplitude (deg) | measured Hz | model Hz | measured damping ratio | model damping "
             "ratio |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {Path(w['trial']).stem} | {w['t_start_s']:.1f} | {_fmt(w.get('amplitude_deg'))} | "
              f"{_fmt3(w['measured_hz'])} | {_fmt3(w['model_hz'])} | {_fmt3(w['measured_damping_ratio'])} | "
              f"{_fmt3(w['model_damping_ratio'])} |" for w in swings]
    if trend is None:
        return lines + ["", "Too few swings, or amplitudes too alike, to say how the swing changes with its size."]
    lo, hi = trend["amplitude_range_deg"]
    power = {k: f"{round(trend[f'{k}_exponent'], 2) + 0.0:+.2f}" for k in SWING_KEYS}  # + 0.0: no "-0.00"
    return lines + ["", f"Over {trend['swings']} swings of {lo:.2g} to {hi:.2g} deg the measured frequency goes as "
                    f"amplitude^{power['measured_hz']} and the damping ratio as "
                    f"amplitude^{power['measured_damping_ratio']}; the identified leg's as "
                    f"amplitude^{power['model_hz']} and ^{power['model_damping_ratio']}. "
                    "A negative exponent is a knee stiffer (or more damped) in small swings than in large ones: the "
                    "short-range stiffness of relaxed muscle, or friction, which the angle alone cannot tell apart. "
                    + ("The identified joint (one K and one B, fitted to the swings' amplitude-weighted medians) "
                       "holds the large swings, not the small ones." if _differs(trend) else
                       "The identified joint changes with the amplitude as the measured swings do.")]


def _differs(trend: dict) -> bool:
    """Whether the measured swings change with their amplitude otherwise than the model's (an exponent 0.05 apart)."""
    return any(abs(trend[f"measured_{k}_exponent"] - trend[f"model_{k}_exponent"]) > TREND_EXPONENT_GAP
               for k in ("hz", "damping_ratio"))


def _fmt3(v: float | None) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v:.3f}"


def targets(session: dict, rows: list[dict], summ: dict) -> list[dict]:
    """The session targets (identification, forecast, held-out correction, run time): measured, and whether held."""
    med = summ["median"]
    named = _named(rows)
    fell = [r for r in named if r["heldout_corrected_nrmsd_pct"] <= 0.9 * r["heldout_nominal_nrmsd_pct"]]
    worst_ident = max(session["ident"].per_recording_nrmsd_pct.values())
    n_trials = len(session["rc"]) + len(rows) + len(session.get("skipped", []))
    per_trial_s = session["elapsed_s"] / max(n_trials, 1)
    return [
        {"target": f"identification NRMSD <= {IDENT_TARGET_PCT:g} % on every recruitment-curve trial",
         "measured": f"worst {worst_ident:.2f} %", "holds": worst_ident <= IDENT_TARGET_PCT},
        _swings_target(session["ident"].extra.get("free_swings", [])),
        {"target": f"forecast median NRMSD <= {FORECAST_TARGET_PCT:g} %",
         "measured": f"{_fmt(med['forecast_nrmsd_pct'])} %",
         "holds": med["forecast_nrmsd_pct"] is not None and med["forecast_nrmsd_pct"] <= FORECAST_TARGET_PCT},
        {"target": "forecast median NRMSD below the never-moving leg's and the seed's remedy's",
         "measured": f"{_fmt(med['forecast_nrmsd_pct'])} % vs {_fmt(med['never_moving_nrmsd_pct'])} % and "
                     f"{_fmt(med['seed_remedy_nrmsd_pct'])} %",
         "holds": med["forecast_nrmsd_pct"] < min(med["never_moving_nrmsd_pct"], med["seed_remedy_nrmsd_pct"])},
        {"target": "held-out NRMSD falls >= 10 % wherever an effect is named, and never rises",
         "measured": f"falls >= 10 % on {len(fell)} of {len(named)}; rises on {len(summ['heldout_rises_where_named'])}",
         "holds": len(fell) == len(named) and not summ["heldout_rises_where_named"]},
        {"target": "median corrected held-out NRMSD <= 20 %",
         "measured": f"{_fmt(med['heldout_corrected_nrmsd_pct'])} %",
         "holds": med["heldout_corrected_nrmsd_pct"] <= 20.0},
        {"target": f"forecast / Hammerstein updated by the same rule, median NRMSD ratio <= {BEATS_RATIO:g}",
         "measured": _fmt_ratio(summ["against_updated_hammerstein"]["median_ratio"]),
         "holds": summ["against_updated_hammerstein"]["beats"]},
        {"target": f"a session of 16 trials in <= 5 min: <= {SESSION_S_PER_TRIAL:.1f} s a trial",
         "measured": f"{per_trial_s:.1f} s a trial ({session['elapsed_s'] / 60:.1f} min for {n_trials}; the machine's "
                     "load counts)", "holds": per_trial_s <= SESSION_S_PER_TRIAL},
    ]


def _swings_target(swings: list[dict]) -> dict:
    """The identified leg's free swings against the recordings' (``identify.json`` ``free_swings``): the median over
    the swings of the relative error of the model's frequency and of its damping ratio."""
    target = (f"free swings: the model's frequency and damping ratio within {100 * SWING_TOLERANCE:.0f} % of the "
              "measured")
    pairs = [(s["model_hz"] / s["measured_hz"] - 1.0, s["model_damping_ratio"] / s["measured_damping_ratio"] - 1.0)
             for s in swings if comparable(s)]
    if not pairs:
        return {"target": target, "measured": "no free swing found", "holds": False}
    hz, zeta = (float(np.median(np.abs(v))) for v in zip(*pairs))
    measured = (f"median absolute error {100 * hz:.0f} % (frequency), {100 * zeta:.0f} % (damping) over {len(pairs)} "
                "swings")
    return {"target": target, "measured": measured, "holds": max(hz, zeta) <= SWING_TOLERANCE}


METHOD = ("How each column is made (`fes_gym/realdata/session.py`): *forecast*: the identified leg with the "
          "quadriceps capacity (Fcm factor) and delay the earlier trials taught (each refitted on its trial together; "
          "the delay a constant of the leg, their median), the capacity carried by a session trend: a robust "
          "log-linear fit of each earlier trial's own capacity on the quadriceps charge delivered before it (falling "
          "only: no recovery in the breaks) and on the current, extrapolated no further than 2x the capacities "
          "seen (this rule was chosen on this one session: other sessions may want another); *never moves*: the "
          "angle before the first pulse, held; *no update*: the identified leg as it is; *seed's remedy*: the "
          "quadriceps Fcm refitted on the previous trial that stimulated it; *Hammerstein*: fitted on the same "
          "recruitment curves, never updated; *Hammerstein updated*: the same model with its quadriceps gain "
          "carried by the forecast's own rule (refitted on the same trials, the same robust charge trend), the fair "
          "baseline; *Ding updated*: Ding's muscle model identified on the same recruitment curves, its quadriceps "
          "A_scale carried by the same rule; *in-sample capacity*: the capacity and delay refitted on the trial itself "
          "(two parameters, in-sample: a bound, not a forecast). The diagnosis runs against the forecast's model; its "
          "effects are reported, and only the capacity is carried to the next trial.")


def _skipped_md(skipped: list[dict]) -> list[str]:
    if not skipped:
        return []
    return (["Trials not walked (in no median and no target; the charge they delivered still counts):", ""]
            + [f"- {s['trial']}: {s['reason']}" for s in skipped] + [""])


def account_md(session_effects: list[dict], withdrawn: list[dict]) -> list[str]:
    """The session's one account (``accounts.one_account``) in words."""
    lines = ["## One account of the session", "",
             "An effect named on two or more trials is judged across them on each trial's 95 % intervals "
             "(`fes_gym/realdata/accounts.py`): constant, or a course with the quadriceps charge delivered (three "
             "trials or more), else contradicted and withdrawn from every trial that named it.", ""]
    for e in (e for e in session_effects if e.get("source") != "joint_account"):
        muscle = f" ({e['muscle']})" if "muscle" in e else ""
        course = ", ".join(f"{n}: {c}" + (f" ({e['slope_per_100_mc'][n]:+.3g} per 100 mC)"
                                           if n in e["slope_per_100_mc"] else "") for n, c in e["course"].items())
        lines.append(f"- **{e['effect']}{muscle}**, named for the session on {len(e['trials'])} trials "
                     f"({', '.join(e['trials'])}): {course}.")
    for e in withdrawn:
        muscle = f" ({e['muscle']})" if "muscle" in e else ""
        lines.append(f"- {e['effect']}{muscle} on {', '.join(e['trials'])}: **withdrawn**, since {e['why']}.")
    if not session_effects and not withdrawn:
        lines.append("- No physics effect is named on more than one trial: each named effect is its trial's own.")
    return lines + [""]


def joint_md(account: dict) -> list[str]:
    """The session fitted as one account (``joint.joint_account``) in words."""
    lines = ["## The session fitted as one account", "",
             "Every stimulated later trial fitted at once (`fes_gym/realdata/joint.py`): the identified leg with the "
             f"session's quadriceps delay ({account.get('quadriceps_delay_ms', '?')} ms), its quadriceps' states "
             "as straight courses in the quadriceps charge delivered before each trial. The form is chosen on "
             "the last trials (" + ", ".join(account.get("held_out", [])) + "), fitted on the earlier ones.", ""]
    if account["chosen_form"] is None:
        return lines + [f"- Not fitted: {account['why']}.", ""]
    lines += ["| form | held-out median NRMSD | median NRMSD, all trials in the fit | at a limit |",
              "|---|---|---|---|"]
    for form, fit in account["forms"].items():
        chosen = " (chosen)" if form == account["chosen_form"] else ""
        lines.append(f"| {form}{chosen} | {_fmt(fit['heldout_median_nrmsd_pct'])} % | "
                     f"{_fmt(median_known(fit['nrmsd_pct'].values()))} % | {', '.join(fit['at_bound']) or '-'} |")
    lines += ["", f"Chosen: {account['why']}.", ""]
    for e in account["named"]:
        (parameter, course), = e["course"].items()
        values = [v[parameter] for v in e["parameters_per_trial"].values()]
        lines.append(f"- **{e['effect']} ({e['muscle']}), {e['state']}**: {parameter} {course}, from "
                     f"{values[0]:.3g} to {values[-1]:.3g} over the session; 95 % intervals "
                     + ", ".join(f"{n} {interval_text(iv)}" for n, iv in e["intervals"].items()) + ".")
    lines += [f"- {e['state']}: not named, since {e['why']}." for e in account["not_named"]]
    if not account["named"]:
        lines.append("- The session's trials together name no state of the quadriceps.")
    return lines + [""]


def muscle_models_md(models: dict, n_trials: int) -> list[str]:
    """The comparison of the muscle models (``muscle_models``) in words."""
    lines = ["## Which muscle model forecasts this leg", "",
             "Each identified on the same recruitment curves and updated by the same rule (the capacity of the "
             "quadriceps' force scale, refitted on the same trials and carried by the same charge trend):", ""]
    for name, med in models["median_nrmsd_pct"].items():
        lines.append(f"- {name}: median {_fmt(med)} %, the best of them on {models['best_on_trials'][name]} of "
                     f"{n_trials} trials.")
    margin = models["runner_up_over_best"]
    if models["best"] is not None:
        clear = (f"the next one's median {margin:.2f}x it" + (": no clear winner" if margin < CLEAR_WIN_RATIO else "")
                 if margin is not None else "the only one walked")
        lines.append(f"- Best by median on this session: **{models['best']}** ({clear}; one session: not a general "
                     "answer).")
    return lines + [""]


def readme(session: dict, rows: list[dict], summ: dict, command: str, figure_names: list[str],
           account: list[str]) -> str:
    med = summ["median"]
    recs = [*session["rc"], *session["recordings"]]
    pw_top = max(max(r.pw_q_us.max(), r.pw_h_us.max()) for r in recs)
    freq = session["rc"][0].metadata.get("frequency_hz", "?")
    lines = ["# A real knee-FES session, end to end", "",
             f"Made by `{command}` ({session['elapsed_s'] / 60:.1f} min) from {len(rows) + len(session['rc'])} "
             "EMA lab logs (read by `fes_gym.datasets.ema`; the logs themselves are not in this repository, only "
             f"what is derived from them). PW is taken as recorded (up to {pw_top:g} us here; the project delivers "
             "at most 420 us): these are recordings, never patterns to deliver. Stimulation frequency "
             f"{freq} Hz ({session['rc'][0].metadata.get('frequency_source', '')}).", "", "## Identification", ""]
    lines += _identification_md(session["ident"], session["hammerstein"], session.get("ding"))
    lines += ["", "## The later trials, in time order", "",
              "NRMSD (Eq. 19, % of the measured range, outside the angle gaps) of each model on the whole trial; "
              "held-out: the diagnosis' last 30 %, nominal (the model in force) and corrected (with the effects "
              "it found).", "",
              "| trial | controller | forecast | never moves | no update | seed's remedy | Hammerstein | Hammerstein "
              "updated | Ding updated | in-sample capacity | effects found | held-out nominal → corrected |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    lines = lines[:-2] + [METHOD, ""] + lines[-2:]
    for r in rows:
        lines.append(f"| {r['trial']} | {r['controller']} | {_fmt(r['forecast_nrmsd_pct'])} | "
                     f"{_fmt(r['never_moving_nrmsd_pct'])} | {_fmt(r['no_update_nrmsd_pct'])} | "
                     f"{_fmt(r['seed_remedy_nrmsd_pct'])} | {_fmt(r['hammerstein_nrmsd_pct'])} | "
                     f"{_fmt(r['hammerstein_updated_nrmsd_pct'])} | {_fmt(r['ding_updated_nrmsd_pct'])} | "
                     f"{_fmt(r['in_sample_capacity_nrmsd_pct'])} (×{r['in_sample_capacity_factor']:.2f}) | "
                     f"{_effects_text(r['effects'])}{_withdrawn_text(r)} | {_fmt(r['heldout_nominal_nrmsd_pct'])} → "
                     f"{_fmt(r['heldout_corrected_nrmsd_pct'])}{' *' if r.get('withdrawn') else ''} |")
    if any(r.get("withdrawn") for r in rows):
        lines += ["", "\\* corrected with the trial's diagnosis as it stood, before an effect it named was withdrawn "
                  "for the session (below): what that form fits of the trial, not what the leg is shown to do."]
    lines += ["", "Medians: " + ", ".join(f"{k.removesuffix('_nrmsd_pct').replace('_', ' ')} {_fmt(v)} %"
                                         for k, v in med.items()) + ".", ""]
    lines += _skipped_md(session.get("skipped", []))
    lines += account
    lines += muscle_models_md(summ["muscle_models"], len(rows))
    lines += ["## Where the physiological model loses", "",
              f"- **Against the Hammerstein model updated by the same rule**: "
              f"{summ['against_updated_hammerstein']['words']}."]
    for other, names in summ["forecast_loses_to"].items():
        lines.append(f"- to the {LABELS[other]}: {len(names)} of {len(rows)} trials"
                     + (f" ({', '.join(names)})" if names else "") + ".")
    lines.append(f"- its own form: even the capacity and delay refitted on each trial itself (in-sample, two "
                 f"parameters) leave a median {_fmt(med['in_sample_capacity_nrmsd_pct'])} %; no update of these two "
                 "alone can forecast better than that.")
    lines.append(f"- the diagnosis names physics on {summ['trials_with_physics']} of {len(rows)} trials, and leaves "
                 f"structure above the noise that its vocabulary does not explain on {len(summ['unexplained'])} of "
                 f"{len(rows)} (`unexplained` in session.json).")
    if summ["heldout_rises_where_named"]:
        lines.append("- the held-out NRMSD rises after the correction on "
                     + ", ".join(summ["heldout_rises_where_named"]) + ".")
    lines += ["", "## Targets", "", "| target | measured | holds |", "|---|---|---|"]
    lines += [f"| {t['target']} | {t['measured']} | {'yes' if t['holds'] else 'no'} |" for t in summ["targets"]]
    lines += ["", figures_md(figure_names), ""]
    return "\n".join(lines)


def write_report(session: dict, out: Path, command: str, outputs: Outputs) -> None:
    """Write session.json, identify.json, the figures and README.md into ``out``, through ``outputs``."""
    rows, session_effects, withdrawn = one_account([tr.to_json() for tr in session["trials"]])
    joint = session["joint_account"]
    session_effects = session_effects + joint["named"]
    summ = summary(rows, session.get("skipped"))
    summ["targets"] = targets(session, rows, summ)
    write_output(outputs, out / "identify.json", json_text(session["ident"].to_json()))
    if session.get("ding") is not None:
        write_output(outputs, out / "identify_ding.json", json_text(session["ding"].to_json()))
    figure_names = _figures(session, out, outputs)
    ident, ham = session["ident"], session["hammerstein"]
    doc = {"command": command, "elapsed_s": round(session["elapsed_s"], 1),
           "identified_on": [Path(r.path).stem for r in session["rc"]],
           "identification": {"nrmsd_pct": ident.nrmsd_pct, "per_recording": ident.per_recording_nrmsd_pct,
                              "hammerstein_nrmsd_pct": ham.nrmsd_pct,
                              "hammerstein_per_recording": ham.per_recording_nrmsd_pct,
                              **({} if session.get("ding") is None else
                                 {"ding_nrmsd_pct": session["ding"].nrmsd_pct,
                                  "ding_per_recording": session["ding"].per_recording_nrmsd_pct})},
           "trials": rows, "skipped": session.get("skipped", []), "session_effects": session_effects,
           "withdrawn_effects": withdrawn, "joint_account": joint, "trial_spread": session["trial_spread"],
           "summary": summ}
    write_output(outputs, out / "hammerstein.json", json_text(ham.to_json()))
    write_output(outputs, out / "session.json", json_text(doc))
    write_output(outputs, out / "README.md", readme(session, rows, summ, command, figure_names,
                                                    account_md(session_effects, withdrawn) + joint_md(joint)
                                                    + spread_md(session["trial_spread"])))
