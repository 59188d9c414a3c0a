"""One account of a session fitted jointly: the leg's constants shared, its states as courses in the charge delivered.

The walk (``session``) forecasts each trial from the earlier ones and diagnoses it alone; a trial's diagnosis then
names what that trial shows against the model in force, so the name depends on that model (issue 32 item 3). Here
every walked trial that stimulates the quadriceps is fitted at once. The leg is the identified one (joint, passive
torque, the hamstrings, the quadriceps' rise and relaxation) with the quadriceps delay the walk learned (a constant
of the leg); what may change within a session is a state of the quadriceps that follows a straight course in the
quadriceps charge Q delivered before each trial (per 100 mC):

- ``capacity``: its force scale (``MuscleModel.force_key``), ln factor = ``capacity_ln0`` + ``capacity_slope`` Q,
  never rising (nothing recovers within the session's short breaks: the walk's rule);
- ``threshold``: besides, its PW-to-recruitment curve moved by ``threshold_us0`` + ``threshold_slope_us`` Q (us),
  the threshold that rises over a session which late trials ask for;
- ``threshold_and_slope``: besides, the curve's rise steeper by ln factor ``steepness_ln0`` + ``steepness_slope`` Q.

Each trial's residual is scaled by its measured range and its sample count, so that the fit minimises the sum of
the trials' squared NRMSD (Eq. 19) and a long trial counts as much as a short one. The 95 % intervals are
cluster-robust by trial (a sandwich over the trials' score sums, x G/(G-1) for G trials): the samples of one
trial are correlated, its trials are the session's independent evidence.

**Which form the session shows** is chosen on trials the fit has not seen: each form is fitted on the earlier
trials and forecasts the last ``HOLD_OUT_SHARE`` of them (at least two) along its courses; a richer form is
chosen only where its held-out median NRMSD is at least ``MIN_HELDOUT_GAIN`` below the simpler one's, then refitted
on every trial. Its states are named for the session only where the data pin them: a course is named where its
slope's 95 % interval excludes 0, a constant shift where its intercept's excludes the identified value, and
neither where any parameter of the form sits at a limit of its range (``effects.base.at_bound``'s rule). Every
form's fit is reported, chosen or not.

The account's names do not depend on a reference model: it has one (the identified leg), by construction. What it
cannot show: a rest level or sensor zero per trial (the identified zero holds throughout), recovery with the time
between trials, the hamstrings' states, a tone between bursts (those stay the trials' own diagnoses').
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from fes_gym.criteria import nrmsd
from fes_gym.diagnose.effects.base import at_bound
from fes_gym.identify import model_angle
from fes_gym.model.muscles import muscle_model_of
from fes_gym.realdata.accounts import Z95

CHARGE_UNIT_MC = 100.0  # courses are per 100 mC of quadriceps charge (the fit's parameters of order 1)
HOLD_OUT_SHARE = 1 / 3  # the last third of the trials (at least MIN_HELD_OUT) judge the forms
MIN_HELD_OUT = 2
MIN_TRIALS = 4  # fewer stimulated trials cannot both fit a course and test it on later ones
MIN_MEASURED = 100  # a trial joins with at least this many measured angle samples, over a range above 0
FD_STEP = 1e-3  # finite-difference step, relative (the parameters are of order 1)
MIN_HELDOUT_GAIN = 0.10  # a richer form must forecast the held-out trials this much better (plausible value)
# name -> (lower, upper, start, identified value); the limits are plausible values: a capacity x0.1-x5 (the walk's),
# a threshold within +-150 us (the diagnosis' recruitment shift), a rise x0.4-x2.5 steeper
PARAMETERS = {
    "capacity_ln0": (math.log(0.1), math.log(5.0), 0.0, 0.0),
    "capacity_slope": (-3.0, 0.0, -0.1, 0.0),
    "threshold_us0": (-150.0, 150.0, 0.0, 0.0),
    "threshold_slope_us": (-100.0, 100.0, 0.0, 0.0),
    "steepness_ln0": (math.log(0.4), math.log(2.5), 0.0, 0.0),
    "steepness_slope": (-1.0, 1.0, 0.0, 0.0),
}
FORMS = {
    "capacity": ("capacity_ln0", "capacity_slope"),
    "threshold": ("capacity_ln0", "capacity_slope", "threshold_us0", "threshold_slope_us"),
    "threshold_and_slope": ("capacity_ln0", "capacity_slope", "threshold_us0", "threshold_slope_us",
                            "steepness_ln0", "steepness_slope"),
}
# the states the courses describe: SPEC §6 effect and parameter it is reported as, its intercept and slope, the
# muscle model's key it moves (``MuscleModel``), and whether the course is in ln (a factor) or the value itself
STATES = {
    "capacity": ("force_capacity_shift", "fcm_factor", "capacity_ln0", "capacity_slope", "force_key", True),
    "threshold": ("recruitment_shift", "threshold_shift_us", "threshold_us0", "threshold_slope_us", "threshold_key",
                  False),
    "steepness": ("recruitment_shift", "slope_factor", "steepness_ln0", "steepness_slope", "slope_key", True),
}


@dataclass
class JointTrial:
    """One trial of the account: its recording and the quadriceps charge (mC) delivered before it."""

    name: str
    rec: object  # fes_gym.datasets.ema.EmaRecording
    charge_before_mc: float


def _values(ident, delay_s: float, p: dict[str, float], charge_mc: float) -> dict[str, float]:
    """identify's values with the quadriceps' states of this trial (its charge) and the session's delay."""
    q = charge_mc / CHARGE_UNIT_MC
    model = muscle_model_of(ident.leg)
    values = dict(ident.values)
    values["quadriceps.delay_s"] = delay_s
    values[f"quadriceps.{model.force_key}"] *= math.exp(p["capacity_ln0"] + p["capacity_slope"] * q)
    shift_us = p.get("threshold_us0", 0.0) + p.get("threshold_slope_us", 0.0) * q
    steepness = math.exp(p.get("steepness_ln0", 0.0) + p.get("steepness_slope", 0.0) * q)
    if shift_us or steepness != 1.0:
        own = {k: values[f"quadriceps.{k}"] for k in model.fitted}
        moved = model.moved_curve(ident.leg, own, shift_us, steepness)
        values.update({f"quadriceps.{k}": v for k, v in moved.items()})
    return values


def trial_angle(ident, delay_s: float, p: dict[str, float], trial: JointTrial) -> np.ndarray:
    """The knee angle (deg) the account gives one trial, as its sensor reads it (``identify.model_angle``)."""
    values = _values(ident, delay_s, p, trial.charge_before_mc)
    return model_angle(ident.leg, values, trial.rec, ident.reference_current_ma)


def _scaled_residual(ident, delay_s, names, x, trial: JointTrial) -> np.ndarray:
    """The trial's residual over its measured samples, scaled so that its sum of squares is Eq. 19's NRMSD^2."""
    rec = trial.rec
    ok = rec.angle_measured()
    measured = rec.knee_angle_deg[ok]
    span = max(float(np.ptp(measured)), 1e-9)
    model = trial_angle(ident, delay_s, dict(zip(names, x)), trial)[ok]
    return (model - measured) / (span * math.sqrt(measured.size))


def nrmsd_pct(ident, delay_s: float, p: dict[str, float], trial: JointTrial) -> float:
    """Eq. 19 over the measured range of the trial, in %, on its measured samples."""
    ok = trial.rec.angle_measured()
    return float(nrmsd(trial_angle(ident, delay_s, p, trial)[ok], trial.rec.knee_angle_deg[ok]))


def _range(name: str) -> list[float]:
    return [round(PARAMETERS[name][0], 5), round(PARAMETERS[name][1], 5)]


@dataclass
class FormFit:
    """A form fitted on some trials: its parameters, their cluster-robust 95 % intervals and what sits at a limit."""

    form: str
    parameters: dict[str, float]
    intervals: dict[str, list[float]]
    at_bound: list[str]
    nfev: int

    def to_json(self) -> dict:
        return {"parameters": {k: round(v, 5) for k, v in self.parameters.items()},
                "intervals": {k: [round(a, 5), round(b, 5)] for k, (a, b) in self.intervals.items()},
                "ranges": {k: _range(k) for k in self.parameters},
                "at_bound": self.at_bound, "nfev": self.nfev}


def _jacobian(resid, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Central differences, one-sided at a bound (the solver's own Jacobian is cut at an active bound)."""
    cols = []
    for i in range(x.size):
        h = FD_STEP * max(1.0, abs(x[i]))
        up, down = x.copy(), x.copy()
        up[i], down[i] = min(x[i] + h, hi[i]), max(x[i] - h, lo[i])
        cols.append((resid(up) - resid(down)) / (up[i] - down[i]))
    return np.column_stack(cols)


def _intervals(jac: np.ndarray, resid: np.ndarray, sizes: list[int]) -> np.ndarray:
    """Cluster-robust (by trial) 95 % half-widths: (J'J)^-1 (sum_g J_g' r_g r_g' J_g) (J'J)^-1 x G/(G-1)."""
    bread = np.linalg.pinv(jac.T @ jac)
    edges = np.cumsum([0, *sizes])
    scores = np.array([jac[a:b].T @ resid[a:b] for a, b in zip(edges[:-1], edges[1:])])
    g = len(sizes)
    cov = bread @ (scores.T @ scores) @ bread * g / max(g - 1, 1)
    return Z95 * np.sqrt(np.maximum(np.diag(cov), 0.0))


def fit_form(ident, delay_s: float, trials: list[JointTrial], form: str, start: dict[str, float] | None = None
             ) -> FormFit:
    """The form fitted on these trials (sum of their squared NRMSD), from ``start`` (a simpler form's fit) or the
    table's starts."""
    names = FORMS[form]
    lo, hi = (np.array([PARAMETERS[n][i] for n in names]) for i in (0, 1))
    x0 = np.clip([(start or {}).get(n, PARAMETERS[n][2]) for n in names], lo + 1e-6, hi - 1e-6)

    def resid(x):
        return np.concatenate([_scaled_residual(ident, delay_s, names, x, t) for t in trials])

    fit = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", diff_step=FD_STEP, max_nfev=200)
    sizes = [int(t.rec.angle_measured().sum()) for t in trials]
    half = _intervals(_jacobian(resid, fit.x, lo, hi), fit.fun, sizes)
    params = {n: float(v) for n, v in zip(names, fit.x)}
    return FormFit(form, params, {n: [v - h, v + h] for (n, v), h in zip(params.items(), half)},
                   at_bound(names, lo, hi, params), int(fit.nfev))


def _held_out(n: int) -> int:
    return max(MIN_HELD_OUT, math.ceil(HOLD_OUT_SHARE * n))


def choose_form(ident, delay_s: float, trials: list[JointTrial]) -> tuple[str, dict[str, float], str]:
    """The form the held-out trials choose (module docstring), each form's held-out median NRMSD (%), and why."""
    n_out = _held_out(len(trials))
    taught, judged = trials[:-n_out], trials[-n_out:]
    heldout, start, chosen, why = {}, None, None, ""
    for form in FORMS:
        fit = fit_form(ident, delay_s, taught, form, start)
        start = fit.parameters
        heldout[form] = float(np.median([nrmsd_pct(ident, delay_s, fit.parameters, t) for t in judged]))
        if chosen is None:
            chosen, why = form, f"the simplest form ({form})"
        elif heldout[form] <= (1.0 - MIN_HELDOUT_GAIN) * heldout[chosen]:
            why = (f"{form} forecasts the {n_out} held-out trials at {heldout[form]:.1f} % against {chosen}'s "
                   f"{heldout[chosen]:.1f} %")
            chosen = form
        else:
            why += (f"; {form} ({heldout[form]:.1f} %) does not forecast the {n_out} held-out trials "
                    f"{100 * MIN_HELDOUT_GAIN:.0f} % better than {chosen} ({heldout[chosen]:.1f} %)")
    return chosen, heldout, why


def _state_entry(ident, fit: FormFit, state: str, trials: list[JointTrial]) -> tuple[dict | None, str]:
    """A state of the fitted form as the session names it (a course, or a constant shift), or None and why the
    data do not show it (module docstring); (None, "") for a state the form does not hold."""
    effect, parameter, a, b, key, in_ln = STATES[state]
    if a not in fit.parameters:
        return None, ""
    (lo_a, hi_a), (lo_b, hi_b) = fit.intervals[a], fit.intervals[b]
    identified = f"quadriceps.{getattr(muscle_model_of(ident.leg), key)}"
    if lo_b > 0 or hi_b < 0:
        course = "course with the charge"
    elif not lo_a <= PARAMETERS[a][3] <= hi_a:
        if identified in ident.fixed:
            return None, (f"{parameter} differs from the identified leg's throughout the session, but the "
                          f"recruitment curves could not pin {identified} (held: {ident.fixed[identified]})")
        course = "constant"
    else:
        return None, "neither its level nor its course in the charge differs from the identified leg's"
    p = fit.parameters

    def value(intercept: float, slope: float, charge_mc: float) -> float:
        v = intercept + slope * charge_mc / CHARGE_UNIT_MC
        return round(math.exp(v) if in_ln else v, 4)

    return {"effect": effect, "muscle": "quadriceps", "source": "joint_account", "state": state,
            "trials": [t.name for t in trials], "course": {parameter: course},
            "parameters_per_trial": {t.name: {parameter: value(p[a], p[b], t.charge_before_mc)} for t in trials},
            "fit": {a: round(p[a], 5), b: round(p[b], 5)},
            "intervals": {a: [round(lo_a, 5), round(hi_a, 5)], b: [round(lo_b, 5), round(hi_b, 5)]},
            "ranges": {n: _range(n) for n in (a, b)}}, ""


def joint_account(ident, delay_s: float, trials: list[JointTrial], progress=lambda text: None) -> dict:
    """The session's joint account (module docstring), JSON-ready: every form's fit on all trials, the held-out
    choice, and the states named for the session (or why none is). A trial with under ``MIN_MEASURED`` measured
    angle samples, or whose angle never moves, is left out."""
    given = len(trials)
    trials = [t for t in trials if t.rec.angle_measured().sum() >= MIN_MEASURED
              and np.ptp(t.rec.knee_angle_deg[t.rec.angle_measured()]) > 0]
    if len(trials) < MIN_TRIALS:
        left_out = (f" ({given - len(trials)} left out: under {MIN_MEASURED} measured angle samples or an angle that "
                    "never moves)") if given > len(trials) else ""
        return {"trials": [t.name for t in trials], "chosen_form": None, "named": [],
                "why": f"{len(trials)} of {given} trials that stimulate the quadriceps can join{left_out}; a joint "
                       f"account needs {MIN_TRIALS}"}
    progress(f"joint account: choosing its form on the last {_held_out(len(trials))} of {len(trials)} trials")
    chosen, heldout, why = choose_form(ident, delay_s, trials)
    progress(f"joint account: {chosen}; fitting every form on all {len(trials)} trials")
    forms, start = {}, None
    for form in FORMS:
        fit = fit_form(ident, delay_s, trials, form, start)
        start = fit.parameters
        forms[form] = {**fit.to_json(), "heldout_median_nrmsd_pct": round(heldout[form], 2),
                       "nrmsd_pct": {t.name: round(nrmsd_pct(ident, delay_s, fit.parameters, t), 2) for t in trials}}
        if form == chosen:
            final = fit
    named, not_named = [], []
    for state in STATES:
        entry, reason = _state_entry(ident, final, state, trials)
        if entry is not None and final.at_bound:
            entry, reason = None, (f"{', '.join(final.at_bound)} at a limit of its range: the form cannot hold the "
                                   "session, so it names nothing")
        if entry is not None:
            named.append(entry)
        elif reason:
            not_named.append({"state": state, "why": reason})
    return {"trials": [t.name for t in trials], "held_out": [t.name for t in trials[-_held_out(len(trials)):]],
            "quadriceps_delay_ms": round(1e3 * delay_s, 1), "chosen_form": chosen, "why": why, "forms": forms,
            "named": named, "not_named": not_named}
