"""Mismatch diagnosis: where a recording departs from the nominal model, which physics explains it,
the fitted correction, and how much better it predicts (SPEC 6).

The steps: simulate the nominal leg under the recorded stimulation; estimate the noise floor from the
residual's high band; locate the windows where the residual stands above it and describe its
signature; fit every candidate of ``models.CANDIDATES`` by bounded least squares on the first 70 % of
the recording; score each by BIC on that part plus its prediction error on the held-out 30 %; keep
the best if it beats ``none`` clearly, then try a second effect on top of it. A candidate's form
switch (``Candidate.choice``: whether the hamstrings fatigue too) is fitted both ways only when the
recording stimulates the hamstrings, and is then charged as one more parameter (in pairs, the way its
single chose; the best pair both ways).

The measurement chain may lag: the seed's 4th-order 30 Hz Butterworth, applied causally rather than
forward-backward, delays the recorded angle by its group delay (9.5 ms at 100 Hz). So every model
without an electromechanical delay carries a measurement lag in [0, 1.25 x that group delay], fitted
(profiled out) on the fitted part, and a delay is named electromechanical only when it beats what the
sensor alone could do. The noise spectrum's shape tells how the filter was applied
(``signals.sensor_filter``); when causally, its group delay is taken off the fitted delay to report
the electromechanical one.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from fes_gym.criteria import nrmsd
from fes_gym.diagnose.models import (CANDIDATES, EXCLUSIVE, SCORE_STEP_S, EffectSet, Schedule, delayed, schedule,
                                     simulate_effects, spec_fatigue)
from fes_gym.diagnose.signals import NoiseFloor, causal_lag_s, filter_lag_s, lowpass, noise_floor, sensor_filter, windows
from fes_gym.model import LegParams
from fes_gym.simulate import simulate

HELDOUT_FRACTION = 0.3  # the last 30 % of the recording is never fitted
ACCEPT_GAIN = 60.0  # criterion gain (chi^2 units) a first effect needs over `none`
PAIR_GAIN = 60.0  # ... and a second effect over the first
PAIR_MIN_REMOVED_PCT = 40.0  # ... removing this share of what the first leaves above the noise
PAIR_GIVE_UP_RATIO = 2.0  # a pair fit whose fitted SSR is still above 2x the best pair's after its probe steps stops
PAIR_ANCHORS = 2  # pairs tried: every pair that contains one of the two best singles (by score) or the
# single that best fits the fitted part (it may extrapolate badly for want of the second effect)
# a second effect must also be of a size that matters (below these it is a form correction of the first)
MIN_SIZE = {"force_capacity_shift": 0.08, "recruitment_shift": 12.0, "fatigue": 6.0, "potentiation": 6.0,
            "electromechanical_delay": 12.0, "passive_stiffness": 0.6}
UNEXPLAINED_RMS_RATIO = 1.5  # corrected residual RMS above 1.5 x noise floor ...
UNEXPLAINED_SMOOTH_RATIO = 2.5  # ... or its slow part above 2.5 x the smoothed noise: structure remains
AMBIGUOUS_GAIN = 10.0  # another single effect whose chi^2 is within this of the first's fits as well
SIG_STEP = 0.025  # a change of the measured/model extension ratio worth putting into words
SENSOR_LAG_MARGIN = 1.25  # the measurement lag allowed is this x the filter's causal group delay
NO_RECOVERY_PER_S = 1e-3  # a fatigue recovery slower than 1/1000 s is none within a session
FIT_XTOL = FIT_FTOL = 1e-5  # least-squares tolerances
PROBE_NFEV = 8  # a shape's starts on both sides of its split run this many steps first; the best goes on, the other ...
PROBE_MARGIN = 0.1  # ... only if its fitted cost is then within 10 % of the best's final fit
LAG = "electromechanical_delay"  # models with this effect fit the whole delay themselves: no sensor lag


def best_lag(t_s: np.ndarray, theta_deg: np.ndarray, meas_deg: np.ndarray, lag_max_s: float) -> float:
    """The measurement lag in [0, lag_max_s] that best aligns theta with meas (Gauss-Newton on the shift)."""
    lag = 0.0
    for _ in range(4):
        th = delayed(t_s, theta_deg, lag) if lag > 0 else theta_deg
        d = np.gradient(th, t_s)
        dd = float(d @ d)
        if dd <= 0.0:
            break
        new = min(max(lag - float((meas_deg - th) @ d) / dd, 0.0), lag_max_s)
        done = abs(new - lag) < 1e-5
        lag = new
        if done:
            break
    return lag


@dataclass
class Fit:
    """One candidate model fitted to the recording."""

    effects: tuple[str, ...]
    params: EffectSet
    theta_deg: np.ndarray
    mu_q: np.ndarray
    ssr_fit_deg2: float
    ssr_heldout_deg2: float
    score: float = 0.0  # BIC on the fitted part + chi^2 on the held-out part (lower is better)
    n_eval: int = 0
    lag_s: float = 0.0  # measurement (sensor) lag fitted with this model
    sensor_lag_s: float = 0.0  # the filter's own lag as read from the noise: not part of an electromechanical delay

    @property
    def ssr_deg2(self) -> float:
        """Squared residual over the whole recording, fitted and held-out parts."""
        return self.ssr_fit_deg2 + self.ssr_heldout_deg2


@dataclass
class Diagnosis:
    """The SPEC 6 answer plus the evidence behind it (arrays for the figure)."""

    subject: str
    effect: str
    explanation: str
    windows: list[list[float]]
    parameters: dict[str, float]
    fit: dict[str, float]
    candidates: list[dict]
    effects: list[dict]
    unexplained: bool
    ambiguous_with: list[str] = field(default_factory=list)
    signature: dict = field(default_factory=dict)
    signature_text: str = ""
    residual_windows: list[list[float]] = field(default_factory=list)
    noise: NoiseFloor | None = None
    t_s: np.ndarray | None = None
    measured_deg: np.ndarray | None = None
    nominal_deg: np.ndarray | None = None
    corrected_deg: np.ndarray | None = None
    pw_q_us: np.ndarray | None = None
    pw_h_us: np.ndarray | None = None
    n_fit: int = 0
    fcm: str = ""
    elapsed_s: float = 0.0

    def to_json(self) -> dict:
        return {
            "subject": self.subject,
            "effect": self.effect,
            "explanation": self.explanation,
            "windows": self.windows,
            "parameters": self.parameters,
            "fit": self.fit,
            "candidates": self.candidates,
            "effects": self.effects,
            "unexplained": self.unexplained,
            "ambiguous_with": self.ambiguous_with,
            "signature": {"text": self.signature_text, **self.signature},
            "residual_windows": self.residual_windows,
            "model": {"fcm": self.fcm, "heldout_fraction": HELDOUT_FRACTION,
                      "heldout_from_s": round(float(self.t_s[self.n_fit]), 3)},
            "elapsed_s": round(self.elapsed_s, 2),
        }


class _Problem:
    """The recording and the leg, with a schedule for the fitted part and one for the whole."""

    def __init__(self, leg: LegParams, t_s, pw_q_us, pw_h_us, measured_deg, noise: NoiseFloor, filter_kind: str):
        self.leg = leg
        self.measured = np.asarray(measured_deg, float)
        self.n = self.measured.size
        self.n_fit = int(round((1.0 - HELDOUT_FRACTION) * (self.n - 1))) + 1
        self.sched_all = schedule(leg, t_s, pw_q_us, pw_h_us, max_step_s=SCORE_STEP_S)
        self.sched_fit = schedule(leg, t_s[: self.n_fit], pw_q_us[: self.n_fit], pw_h_us[: self.n_fit])
        self.var_white = noise.white_deg**2
        self.n_eval = 0
        self.t = np.asarray(t_s, float)
        fs = (self.n - 1) / (self.t[-1] - self.t[0])
        self.filter_kind = filter_kind
        self.sensor_lag_s = filter_lag_s(filter_kind, fs)  # what the filter, as read, delays the angle by
        self.lag_max_s = SENSOR_LAG_MARGIN * causal_lag_s(fs)  # profiled in every model without a delay
        self.last_lags = np.zeros(0)
        self.pulls_hamstrings = bool(np.any(np.asarray(pw_h_us) > 0))  # form switches (``choice``) are tried

    def choices(self, effects: tuple[str, ...]) -> list[tuple[str, str]]:
        """The (effect, switch) pairs tried both ways for this recording."""
        return [(e, CANDIDATES[e].choice) for e in effects if CANDIDATES[e].choice and self.pulls_hamstrings]

    def run(self, sets: list[EffectSet], sched: Schedule):
        """Angles of each effect set, each delayed by its own best sensor lag on the fitted part
        (none for sets with an electromechanical delay); the lags go to ``last_lags``."""
        self.n_eval += len(sets)
        theta, mu = simulate_effects(self.leg, sched, sets)
        lags = np.zeros(len(sets))
        if self.lag_max_s > 0:
            nf = self.n_fit
            for b, eff in enumerate(sets):
                if LAG in eff:
                    continue
                lags[b] = best_lag(self.t[:nf], theta[b, :nf], self.measured[:nf], self.lag_max_s)
                if lags[b] > 0:
                    n = theta.shape[1]
                    theta[b] = delayed(self.t[:n], theta[b], lags[b])
        self.last_lags = lags
        return theta, mu

    def finish(self, effects: tuple[str, ...], params: EffectSet, n_eval: int = 0) -> Fit:
        theta, mu = self.run([params], self.sched_all)
        r = self.measured - theta[0]
        ssr_fit = float(r[: self.n_fit] @ r[: self.n_fit])
        ssr_held = float(r[self.n_fit:] @ r[self.n_fit:])
        k = (sum(len(CANDIDATES[e].names) for e in effects) + len(self.choices(effects))
             + (self.lag_max_s > 0 and LAG not in effects))
        score = (ssr_fit + ssr_held) / self.var_white + k * math.log(self.n_fit)
        return Fit(effects, params, theta[0], mu[0], ssr_fit, ssr_held, score, n_eval, float(self.last_lags[0]),
                   self.sensor_lag_s)


def _to_set(effects: tuple[str, ...], z: np.ndarray, fixed: EffectSet | None = None) -> EffectSet:
    out, i = {}, 0
    for e in effects:
        names = CANDIDATES[e].names
        out[e] = {n: float(v) for n, v in zip(names, z[i:i + len(names)])} | (fixed or {}).get(e, {})
        i += len(names)
    return out


def fit_effects(prob: _Problem, effects: tuple[str, ...], starts: list[np.ndarray] | None = None,
                switches: EffectSet | None = None, give_up_above: float | None = None) -> Fit:
    """``_fit_continuous`` for each setting of the effects' form switches (only the settings in ``switches``
    where it names one); the best by score."""
    tried = prob.choices(effects)
    best = None
    for values in itertools.product((1.0, 0.0), repeat=len(tried)):
        fixed: EffectSet = {}
        for (e, name), v in zip(tried, values):
            fixed.setdefault(e, {})[name] = v
        if any(fixed[e][n] != v for e, sw in (switches or {}).items() if e in fixed for n, v in sw.items()):
            continue
        fit = _fit_continuous(prob, effects, starts, fixed, give_up_above)
        best = fit if best is None or fit.score < best.score else best
    return best


def _fit_continuous(prob: _Problem, effects: tuple[str, ...], starts: list[np.ndarray] | None, fixed: EffectSet,
                    give_up_above: float | None = None) -> Fit:
    """Bounded least squares on the fitted part from the best of a coarse grid (or of ``starts``); with a
    ``shape`` parameter, also from the best start on the other side of its split when the grid leaves it
    close to the best: then each start first for ``PROBE_NFEV`` steps, the best of them on to the end, and
    the other only if it is by then within ``PROBE_MARGIN`` of that one's final cost. The best fit on the
    fitted part is kept (the held-out part stays out of every choice). With ``give_up_above`` (a fitted
    cost, SSR / 2), the fit stops after the probe steps when it is still above that: a model left there,
    far worse than another already fitted, is not worth the iterations."""
    lo = np.array([v for e in effects for v in CANDIDATES[e].lower])
    hi = np.array([v for e in effects for v in CANDIDATES[e].upper])
    if starts is None:
        starts = [np.array(z) for z in itertools.product(*[g for e in effects for g in CANDIDATES[e].grid])]
    starts = [np.clip(z, lo, hi) for z in starts]
    n0 = prob.n_eval
    meas = prob.measured[: prob.n_fit]
    theta, _ = prob.run([_to_set(effects, z, fixed) for z in starts], prob.sched_fit)
    ssr = ((theta - meas) ** 2).sum(axis=1)
    names = [(e, n) for e in effects for n in CANDIDATES[e].names]
    shape_at = [i for i, (e, n) in enumerate(names) if n == CANDIDATES[e].shape]
    split = np.array([CANDIDATES[names[i][0]].shape_split for i in shape_at])
    best_of_form: dict[tuple[bool, ...], int] = {}
    for i in np.argsort(ssr, kind="stable"):
        best_of_form.setdefault(tuple(starts[i][shape_at] < split), int(i))
    ratio = max([CANDIDATES[names[i][0]].shape_start_ratio for i in shape_at], default=1.0)
    z0s = [starts[i] for i in best_of_form.values() if ssr[i] <= ratio * ssr.min()]

    def resid(z):
        th, _ = prob.run([_to_set(effects, z, fixed)], prob.sched_fit)
        return th[0] - meas

    budget = 25 * lo.size + 10

    def solve(z0, max_nfev):
        # diff_step 1e-3 (relative, >= 1e-3 absolute): above the integrator's switching roughness
        return least_squares(resid, z0, bounds=(lo, hi), diff_step=1e-3, x_scale=(hi - lo) / 10.0,
                             xtol=FIT_XTOL, ftol=FIT_FTOL, max_nfev=max_nfev)

    if len(z0s) == 1 and give_up_above is None:
        sol = solve(z0s[0], budget)
    else:  # each form's start a few steps; the best on to the end, another only if then close to it
        probes = sorted((solve(z0, PROBE_NFEV) for z0 in z0s), key=lambda r: r.cost)
        sol = probes[0]
        if sol.status == 0 and (give_up_above is None or sol.cost <= give_up_above):
            sol = solve(sol.x, budget - sol.nfev)
        for other in probes[1:]:
            if other.status == 0 and other.cost <= (1.0 + PROBE_MARGIN) * sol.cost:
                other = solve(other.x, budget - other.nfev)
            sol = other if other.cost < sol.cost else sol
    return prob.finish(effects, _to_set(effects, sol.x, fixed), prob.n_eval - n0)


def _vector(fit: Fit) -> np.ndarray:
    return np.array([fit.params[e][n] for e in fit.effects for n in CANDIDATES[e].names])


def _shares_pct(ssr: dict[tuple[str, ...], float], chosen: tuple[str, ...], mismatch: float) -> dict[str, float]:
    """Share of the mismatch each effect explains (Shapley split over the effects of the final model)."""
    if len(chosen) == 1:
        return {chosen[0]: 100.0 * (ssr[()] - ssr[chosen]) / mismatch}
    a, b = chosen
    both = ssr[chosen]
    return {
        a: 50.0 * ((ssr[()] - ssr[(a,)]) + (ssr[(b,)] - both)) / mismatch,
        b: 50.0 * ((ssr[()] - ssr[(b,)]) + (ssr[(a,)] - both)) / mismatch,
    }


def _fit_pairs(prob: _Problem, fits: dict[tuple[str, ...], Fit], anchors: list[str]) -> tuple[str, ...] | None:
    """Fit every pair that contains an anchor (the best singles), each started from the anchor's fit
    combined with the other effect's own fit or grid; returns the best pair (fits are added to ``fits``).
    A pair still above ``PAIR_GIVE_UP_RATIO`` x the best pair so far after the probe steps stops there
    (its score is then that of a partial fit). A form switch keeps the setting its single fit chose; only
    the best pair is then refitted with the other setting too (from the pair's own fit), and keeps the
    better by score."""
    order = list(CANDIDATES)
    switches = {e: {CANDIDATES[e].choice: fits[(e,)].params[e][CANDIDATES[e].choice]}
                for e in CANDIDATES if prob.choices((e,))}
    for a in anchors:
        for e in order:
            pair = tuple(sorted((a, e), key=order.index))
            if e == a or pair in fits or frozenset(pair) in EXCLUSIVE:
                continue
            seconds = [_vector(fits[(e,)])] + [np.array(z) for z in itertools.product(*CANDIDATES[e].grid)]
            starts = [np.concatenate([_vector(fits[(a,)]), z2] if pair[0] == a else [z2, _vector(fits[(a,)])])
                      for z2 in seconds]
            done = [fits[k].ssr_fit_deg2 / 2.0 for k in fits if len(k) == 2]
            fits[pair] = fit_effects(prob, pair, starts, switches, PAIR_GIVE_UP_RATIO * min(done) if done else None)
    pairs = [k for k in fits if len(k) == 2]
    if not pairs:
        return None
    best = min(pairs, key=lambda k: fits[k].score)
    other = {e: {n: 1.0 - v for n, v in sw.items()} for e, sw in switches.items() if e in best}
    if other:
        refit = fit_effects(prob, best, [_vector(fits[best])], other)
        refit.n_eval += fits[best].n_eval
        fits[best] = refit if refit.score < fits[best].score else fits[best]
    return best  # a refit only ever lowers its score: still the best pair


def diagnose(leg: LegParams, t_s, pw_q_us, pw_h_us, measured_deg) -> Diagnosis:
    """Diagnose one recording against ``leg`` (the model as identified)."""
    t0 = time.perf_counter()
    t = np.asarray(t_s, float)
    pw_q = np.asarray(pw_q_us, float)
    pw_h = np.zeros_like(t) if pw_h_us is None else np.asarray(pw_h_us, float)
    meas = np.asarray(measured_deg, float)
    fs = (t.size - 1) / (t[-1] - t[0])
    nominal_run = simulate(leg, t, pw_q, pw_h)
    r0 = meas - nominal_run.theta_deg
    noise = noise_floor(r0, fs, leg.frequency_hz)
    filter_kind, filter_misfit = sensor_filter(r0, fs, leg.frequency_hz)
    prob = _Problem(leg, t, pw_q, pw_h, meas, noise, filter_kind)

    fits: dict[tuple[str, ...], Fit] = {(): prob.finish((), {})}
    for e in CANDIDATES:
        fits[(e,)] = fit_effects(prob, (e,))
    singles = sorted(CANDIDATES, key=lambda e: fits[(e,)].score)
    chosen: tuple[str, ...] = ()
    if fits[()].score - fits[(singles[0],)].score > ACCEPT_GAIN:
        chosen = (singles[0],)
        first = fits[chosen]
        excess = first.ssr_deg2 - prob.n * noise.rms_deg**2
        # a second effect can gain at most what the first leaves above the noise: skip when that is too little
        anchors = list(dict.fromkeys([*singles[:PAIR_ANCHORS], min(singles, key=lambda e: fits[(e,)].ssr_fit_deg2)]))
        best_pair = _fit_pairs(prob, fits, anchors) if excess / prob.var_white > PAIR_GAIN else None
        if best_pair:
            removed_pct = 100.0 * (first.ssr_deg2 - fits[best_pair].ssr_deg2) / max(excess, 1e-9)
            if (fits[chosen].score - fits[best_pair].score > PAIR_GAIN and removed_pct >= PAIR_MIN_REMOVED_PCT
                    and all(effect_size(e, fits[best_pair]) >= MIN_SIZE[e] for e in best_pair)):
                chosen = best_pair
    ssr = {k: f.ssr_deg2 for k, f in fits.items()}
    chi2 = {k: v / prob.var_white for k, v in ssr.items()}
    shift, recruit = ("force_capacity_shift",), ("recruitment_shift",)
    if chosen == recruit and chi2[shift] - chi2[recruit] < AMBIGUOUS_GAIN:
        chosen = shift  # not separable here (one PW level): the seed's own finding, an Fcm change, comes first
    final = fits[chosen]
    mismatch = max(ssr[()] - prob.n * noise.rms_deg**2, 1e-9)
    shares = _shares_pct(ssr, chosen, mismatch) if chosen else {}
    ranked = sorted(chosen, key=lambda e: -shares[e])

    rc = meas - final.theta_deg
    smooth_rms = float(np.sqrt(np.mean(lowpass(rc, fs) ** 2)))
    unexplained = bool(np.sqrt(np.mean(rc**2)) > UNEXPLAINED_RMS_RATIO * noise.rms_deg
                       or smooth_rms > UNEXPLAINED_SMOOTH_RATIO * noise.smoothed_deg(2.0))

    sig = signature(t, pw_q, meas, nominal_run, leg)
    sig_text = describe_signature(sig)
    res_sig = signature(t, pw_q, meas, nominal_run, leg, corrected_deg=final.theta_deg) if unexplained and chosen else None

    n_fit = prob.n_fit
    nom = nominal_run.theta_deg

    def parts(model_deg):  # NRMSD on the fitted part and on the held-out part
        return _nrmsd(model_deg[:n_fit], meas[:n_fit]), _nrmsd(model_deg[n_fit:], meas[n_fit:])

    (nom_fit, nom_held), (cor_fit, cor_held) = parts(nom), parts(final.theta_deg)
    fit_fig = {
        "nominal_nrmsd_pct": nom_fit,
        "corrected_nrmsd_pct": cor_fit,
        "heldout_nominal_nrmsd_pct": nom_held,
        "heldout_corrected_nrmsd_pct": cor_held,
        "noise_floor_deg": round(noise.rms_deg, 4),
        "measurement_lag_ms": round(1e3 * final.lag_s, 2),
        "measurement_filter": filter_kind,
        "measurement_filter_misfit_db": round(filter_misfit, 2) if math.isfinite(filter_misfit) else None,
        "measurement_filter_lag_ms": round(1e3 * prob.sensor_lag_s, 2),
        "noise_floor_nrmsd_pct": _pct(noise.rms_deg, meas[:n_fit]),
        "heldout_noise_floor_nrmsd_pct": _pct(noise.rms_deg, meas[n_fit:]),
    }
    candidates = [{"effect": "none", "score": 0.0, "nrmsd_pct": nom_held, "fit_nrmsd_pct": nom_fit, "parameters": {}}]
    for k, f in fits.items():
        if k:
            f_fit, f_held = parts(f.theta_deg)
            candidates.append({"effect": "+".join(k), "score": round(fits[()].score - f.score, 1), "nrmsd_pct": f_held,
                               "fit_nrmsd_pct": f_fit, "parameters": {e: _report_params(e, f, leg) for e in k}})
    candidates.sort(key=lambda c: -c["score"])
    effects = [{"effect": e, "parameters": _report_params(e, final, leg), "explained_pct": round(max(0.0, min(100.0, shares[e])), 1)}
               for e in ranked]
    top = ranked[0] if ranked else "none"
    remaining = remaining_words(t, meas, final.theta_deg, noise, leg, pw_h) if unexplained else ""
    explanation = explain(ranked, final, leg, sig_text, unexplained, res_sig, remaining)
    # (for a single effect only: in a pair, each single is a partial fit and alike ones say nothing)
    ambiguous = [e for e in singles if len(chosen) == 1 and e not in chosen
                 and chi2[(e,)] - chi2[chosen] < AMBIGUOUS_GAIN]
    if ambiguous:
        why = (" (at one PW level a capacity change and a recruitment change look alike)"
               if {ranked[0], *ambiguous} <= {"force_capacity_shift", "recruitment_shift"} else "")
        explanation += (" This recording cannot tell it apart from " + " or ".join(ambiguous) + ", which fits as well"
                        + why + ": a protocol with more varied stimulation would.")
    if prob.sensor_lag_s > 0 and LAG in chosen:
        explanation += (f" The noise spectrum shows the 30 Hz anti-noise filter applied causally: its "
                        f"{1e3 * prob.sensor_lag_s:.1f} ms lag is not counted in the electromechanical delay.")
    if final.lag_s > 2e-3:
        explanation += (f" The recorded angle lags every model by {1e3 * final.lag_s:.0f} ms, no more than the "
                        "30 Hz anti-noise filter adds when applied causally: treated as the sensor's lag, not as physiology.")
    r_base = meas - fits[()].theta_deg  # the nominal model seen through the sensor (its lag, if any)
    return Diagnosis(
        subject=leg.name, effect=top, explanation=explanation, windows=windows(t, r_base, noise),
        parameters=effects[0]["parameters"] if effects else {}, fit=fit_fig, candidates=candidates,
        effects=effects if effects else [{"effect": "none", "parameters": {}, "explained_pct": 0.0}],
        unexplained=unexplained, ambiguous_with=ambiguous, signature=sig, signature_text=sig_text,
        residual_windows=windows(t, rc, noise), noise=noise, t_s=t, measured_deg=meas, nominal_deg=nom,
        corrected_deg=final.theta_deg, pw_q_us=pw_q, pw_h_us=pw_h, n_fit=n_fit, fcm=leg.fcm,
        elapsed_s=time.perf_counter() - t0,
    )


def _nrmsd(model_deg: np.ndarray, measured_deg: np.ndarray) -> float:
    """Eq. 19 of model against measurement, normalised by the measured range (as the seed's Table 2);
    0 for a recording that does not move."""
    return round(nrmsd(model_deg, measured_deg), 3) if np.ptp(measured_deg) > 0 else 0.0


def _pct(dev_deg: float, measured_deg: np.ndarray) -> float:
    """An RMS deviation (deg) as a share of the measured range: the NRMSD of a model off by it throughout."""
    return _nrmsd(np.asarray(measured_deg) + dev_deg, measured_deg)


def effect_size(effect: str, fit: Fit) -> float:
    """One size per effect, in the unit of ``MIN_SIZE`` (capacity change in %, us, ms, N m)."""
    p = fit.params[effect]
    if effect == "force_capacity_shift":
        return abs(p["fcm_factor"] - 1.0)
    if effect == "recruitment_shift":
        return abs(p["threshold_shift_us"])
    if effect in ("fatigue", "potentiation"):
        return abs(100.0 * float(fit.mu_q[-1]) - 100.0)
    if effect == "electromechanical_delay":
        return physiological_delay_ms(fit)
    return p["torque_at_60deg_nm"]


def physiological_delay_ms(fit: Fit) -> float:
    """The fitted delay less what a causally applied anti-noise filter adds to it."""
    return max(fit.params[LAG]["delay_ms"] - 1e3 * fit.sensor_lag_s, 0.0)


def _report_params(effect: str, fit: Fit, leg: LegParams) -> dict[str, float]:
    """The fitted parameters with their derived, physically read sizes."""
    p = dict(fit.params[effect])
    if effect == "force_capacity_shift":
        p["fcm_n"] = p["fcm_factor"] * leg.quadriceps.fcm_n
    elif effect == "recruitment_shift":
        p["c3"] = leg.quadriceps.c3 + p["threshold_shift_us"] / leg.pw_scale_us
        p["c2"] = leg.quadriceps.c2 * p["slope_factor"]
    elif effect in ("fatigue", "potentiation"):
        p["capacity_end_pct"] = 100.0 * float(fit.mu_q[-1])
        if effect == "fatigue" and p["recovery_per_s"] > NO_RECOVERY_PER_S:
            p["t_rec_s"] = 1.0 / p["recovery_per_s"]
        if effect == "fatigue" and p["curvature"] > 1.0:  # a floor above 0: SPEC's own (mu_min, T_fat)
            p["mu_min"], p["t_fat_s"] = spec_fatigue(p["loss_rate_per_s"], p["curvature"])
    elif effect == "passive_stiffness":
        p["width_deg"] = math.degrees(p["width_rad"])
    elif effect == LAG:
        p["total_delay_ms"] = p["delay_ms"]
        p["sensor_lag_ms"] = 1e3 * fit.sensor_lag_s
        p["delay_ms"] = physiological_delay_ms(fit)
    return {k: round(float(v), 4) for k, v in p.items()}


def signature(t_s, pw_q_us, measured_deg, nominal_run, leg: LegParams, corrected_deg=None) -> dict:
    """Numbers that describe the residual: strength ratio, its trend with delivered stimulation, its
    dependence on angle and PW, and the lag that best aligns model and measurement."""
    model = nominal_run.theta_deg if corrected_deg is None else np.asarray(corrected_deg)
    theta0 = math.degrees(leg.theta0_rad)
    ext_model = theta0 - model
    ext_meas = theta0 - measured_deg
    fs = (t_s.size - 1) / (t_s[-1] - t_s[0])
    active = ext_model > max(5.0, 0.15 * ext_model.max())
    out: dict = {"active_fraction": round(float(active.mean()), 3)}
    if active.sum() < 20:
        return out
    ratio = lowpass(ext_meas, fs) [active] / ext_model[active]
    out["extension_ratio"] = round(float(np.median(ratio)), 3)
    cum = np.cumsum(nominal_run.alpha_q) / fs  # delivered stimulation, recruitment x seconds
    c = cum[active]
    third = np.quantile(c, [1 / 3, 2 / 3])
    out["ratio_early"] = round(float(np.median(ratio[c <= third[0]])), 3)
    out["ratio_late"] = round(float(np.median(ratio[c >= third[1]])), 3)
    e = ext_model[active]
    hi_e = e >= np.quantile(e, 0.75)
    out["ratio_most_extended"] = round(float(np.median(ratio[hi_e])), 3)
    out["ratio_least_extended"] = round(float(np.median(ratio[e <= np.quantile(e, 0.4)])), 3)
    pw = pw_q_us[active]
    lo_pw, hi_pw = pw < np.quantile(pw, 0.35), pw > np.quantile(pw, 0.65)
    if lo_pw.sum() > 10 and hi_pw.sum() > 10 and np.quantile(pw, 0.65) - np.quantile(pw, 0.35) > 20:
        out["ratio_low_pw"] = round(float(np.median(ratio[lo_pw])), 3)
        out["ratio_high_pw"] = round(float(np.median(ratio[hi_pw])), 3)
    r = measured_deg - model
    fq = nominal_run.fq_n
    if np.std(fq) > 0 and np.std(r) > 0:
        out["force_correlation"] = round(float(np.corrcoef(lowpass(r, fs), fq)[0, 1]), 3)
    dth = np.gradient(model, t_s)
    lag = -float(r @ dth / (dth @ dth))  # r ~ -lag * theta' for a small time shift
    out["lag_ms"] = round(1e3 * lag, 1)
    den = float(r @ r)
    out["lag_explains_pct"] = round(100.0 * (1.0 - float((r + lag * dth) @ (r + lag * dth)) / den), 1) if den > 0 else 0.0
    return out


def describe_signature(sig: dict) -> str:
    """The signature in words."""
    if "extension_ratio" not in sig:
        return "The leg barely moved, so the residual has no usable signature."
    words = []
    ratio = sig["extension_ratio"]
    if abs(ratio - 1) > 0.03:
        words.append(f"the leg extends {abs(ratio - 1) * 100:.0f} % {'more' if ratio > 1 else 'less'} than predicted")
    if abs(sig.get("force_correlation", 0.0)) > 0.8:
        words.append(f"the gap scales with the predicted quadriceps force (correlation {sig['force_correlation']:+.2f})")
    d = sig["ratio_late"] - sig["ratio_early"]
    if abs(d) > SIG_STEP:
        words.append(f"the gap {'grows' if (d < 0) == (ratio < 1) else 'shrinks'} with the stimulation delivered "
                     f"(ratio {sig['ratio_early']:.2f} early, {sig['ratio_late']:.2f} late)")
    da = sig["ratio_most_extended"] - sig["ratio_least_extended"]
    if abs(da) > SIG_STEP:
        words.append(f"it depends on angle (ratio {sig['ratio_least_extended']:.2f} near rest, "
                     f"{sig['ratio_most_extended']:.2f} at the largest extensions)")
    if "ratio_low_pw" in sig and abs(sig["ratio_high_pw"] - sig["ratio_low_pw"]) > SIG_STEP:
        words.append(f"it depends on PW level (ratio {sig['ratio_low_pw']:.2f} at low PW, {sig['ratio_high_pw']:.2f} at high PW)")
    if sig["lag_explains_pct"] > 50 and abs(sig["lag_ms"]) > 5:
        words.append(f"the measurement {'lags' if sig['lag_ms'] > 0 else 'leads'} the model by about "
                     f"{abs(sig['lag_ms']):.0f} ms ({sig['lag_explains_pct']:.0f} % of the residual is a time shift)")
    if not words:
        return NO_PATTERN
    return "Signature: " + "; ".join(words) + "."


NO_PATTERN = "No clear pattern: the residual looks like noise."


def remaining_words(t_s, measured_deg, model_deg, noise: NoiseFloor, leg: LegParams, pw_h_us=None) -> str:
    """Size and place of what a model leaves above the noise, in words."""
    r = np.asarray(measured_deg) - np.asarray(model_deg)
    ratio = float(np.sqrt(np.mean(r**2))) / max(noise.rms_deg, 1e-12)
    lifted = (math.degrees(leg.theta0_rad) - np.asarray(model_deg)) > 5.0
    share = 100.0 * float((r[lifted] ** 2).sum() / max((r**2).sum(), 1e-12))
    ham = ""
    if pw_h_us is not None and np.any(np.asarray(pw_h_us) > 0):
        on = np.asarray(pw_h_us) > 0
        k = max(1, int(round(0.5 * noise.fs_hz)))  # and the half second after each hamstring burst
        on = np.convolve(on.astype(float), np.ones(k + 1))[: on.size] > 0
        ham = f", {100.0 * float((r[on] ** 2).sum() / max((r**2).sum(), 1e-12)):.0f} % while the hamstrings pull"
    smooth = np.abs(lowpass(r, noise.fs_hz))
    ws = windows(t_s, r, noise)
    where = ""
    if ws:
        peak = max(ws, key=lambda w: smooth[(t_s >= w[0]) & (t_s <= w[1])].max())
        where = f", largest at {peak[0]:.1f}-{peak[1]:.1f} s ({len(ws)} window(s) in all)"
    return (f"What remains is {ratio:.1f}x the noise floor (RMS), {share:.0f} % of it while stimulation lifts the "
            f"leg{ham}{where}")


def explain(ranked: list[str], final: Fit, leg: LegParams, sig_text: str, unexplained: bool, res_sig: dict | None,
            remaining: str = "") -> str:
    """One or two sentences a clinician's engineer can act on."""
    if not ranked:
        if unexplained:
            return ("The recording departs from the model beyond the noise, but none of the known effects "
                    "explains it. " + (sig_text if sig_text != NO_PATTERN else remaining + ": no simple pattern."))
        return "The recording matches the nominal model within measurement noise: no effect is needed."
    parts = [_effect_words(e, final, leg) for e in ranked]
    text = parts[0] if len(parts) == 1 else parts[0] + " In addition, " + parts[1][0].lower() + parts[1][1:]
    if unexplained:
        rest = describe_signature(res_sig) if res_sig else NO_PATTERN
        text += " Structure above the noise remains after this correction. " + remaining + (
            "; " + rest.removeprefix("Signature: ") if rest != NO_PATTERN else
            ": no simple pattern in strength, angle, PW or timing, so the effect's form likely differs from the "
            "candidate's (or a further effect is at work).")
    return text


def _effect_words(effect: str, fit: Fit, leg: LegParams) -> str:
    p = fit.params[effect]
    fcm = leg.quadriceps.fcm_n
    if effect == "force_capacity_shift":
        s = p["fcm_factor"]
        k = p.get("kcm_ratio", 1.0)
        stiff = "" if abs(k - 1) < 0.1 else f" (its stiffness capacity Kcm x{s * k:.2f}, not in proportion)"
        return (f"The quadriceps is {'stronger' if s > 1 else 'weaker'} than its model throughout the session: "
                f"force capacity x{s:.2f}, Fcm about {s * fcm:.0f} N instead of {fcm:.0f} N{stiff}.")
    if effect == "recruitment_shift":
        d = p["threshold_shift_us"]
        c3_us = leg.quadriceps.c3 * leg.pw_max_us
        slope = p.get("slope_factor", 1.0)
        steep = "" if abs(slope - 1) < 0.05 else f", its slope x{slope:.2f} ({'steeper' if slope > 1 else 'flatter'})"
        return (f"The PW-to-recruitment curve has moved by {d:+.0f} us (half recruitment at {c3_us + d:.0f} us "
                f"instead of {c3_us:.0f} us{steep}), as after an electrode shift: the same PW recruits "
                f"{'fewer' if d > 0 else 'more'} fibres.")
    if effect == "fatigue":
        r0, c = 100.0 * p["loss_rate_per_s"], p["curvature"]
        per_s = f"{r0:.1f} % of its force per s of full stimulation (all fibres recruited)"
        if c > 1.0:
            mu_min, t_fat = spec_fatigue(p["loss_rate_per_s"], c)
            shape = (f"At first it loses {per_s}, slowing toward a floor of {100 * mu_min:.0f} % (fatigue time "
                     f"constant {t_fat:.0f} s of stimulation)")
        elif c < 0.1:
            shape = f"It loses {per_s} at a steady rate, no floor reached (a linear loss)"
        else:
            shape = (f"At first it loses {per_s}, a little less as it falls, no floor reached (curvature {c:.2f}: "
                     "0 is a linear loss, 1 a loss toward 0)")
        rate = p["recovery_per_s"]
        rec = f"recovery time constant {1 / rate:.0f} s" if rate > NO_RECOVERY_PER_S else "no recovery in the rests"
        who = " (the hamstrings do not fatigue)" if p.get("hamstrings", 1.0) == 0.0 else ""
        return (f"The quadriceps fatigues{who}: its force capacity falls with the stimulation delivered, to "
                f"{100 * fit.mu_q[-1]:.0f} % of the initial value by the end. {shape}; {rec}.")
    if effect == "potentiation":
        return (f"The quadriceps potentiates: its force capacity rises with the stimulation delivered, to "
                f"{100 * fit.mu_q[-1]:.0f} % of the initial value by the end (time constant {p['t_pot_s']:.0f} s, "
                f"ceiling {100 * p['mu_max']:.0f} %).")
    if effect == "electromechanical_delay":
        return (f"Force follows each pulse {physiological_delay_ms(fit):.0f} ms later than the model says "
                "(electromechanical delay).")
    side = p.get("shape", 0.0)
    where = ("acting mostly toward full extension" if side > 0.75 else "stronger toward full extension than toward flexion"
             if side >= 0.25 else "symmetric about rest")
    shape = ("cubic in the angle from rest" if side < -0.75 else f"shape width {math.degrees(p['width_rad']):.0f} deg"
             + (", partly cubic" if side < -0.25 else ""))
    return (f"A passive joint torque beyond gravity resists movement away from rest, growing steeply toward "
            f"the ends of the range: {p['torque_at_60deg_nm']:.1f} N m at 60 deg of extension from rest "
            f"({shape}, {where}).")
