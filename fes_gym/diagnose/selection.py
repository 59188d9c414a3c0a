"""Model selection: every candidate of ``effects.CANDIDATES`` fitted by bounded least squares on the
fitted part of the recording, with a measurement lag profiled out, and scored by BIC on that part plus
its prediction error on the held-out part; pairs of effects started from their singles' fits.

A candidate's form switch (``Effect.choice``: whether the hamstrings fatigue too) is fitted both ways
only when the recording stimulates the hamstrings, and is then charged as one more parameter (in pairs,
the way its single chose; the best pair both ways).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.optimize import least_squares

from fes_gym.diagnose.effects import CANDIDATES, EXCLUSIVE
from fes_gym.diagnose.models import (
    SCORE_STEP_S,
    Schedule,
    delayed,
    delivered_activation_s,
    kernel_inputs,
    schedule,
    simulate_effects,
)
from fes_gym.diagnose.results import EffectSet, Fit, Gain
from fes_gym.diagnose.signals import NoiseFloor, causal_lag_s, filter_lag_s
from fes_gym.identify import autocorrelation_time
from fes_gym.model import LegParams

HELDOUT_FRACTION = 0.3  # the last 30 % of the recording is never fitted
PAIR_GIVE_UP_RATIO = 2.0  # a pair fit whose fitted SSR is still above 2x the best pair's after its probe steps stops
SENSOR_LAG_MARGIN = 1.25  # the measurement lag allowed is this x the filter's causal group delay
FIT_XTOL = FIT_FTOL = 1e-5  # least-squares tolerances
PROBE_NFEV = 8  # a shape's starts on both sides of its split run this many steps first; the best goes on, the other ...
PROBE_MARGIN = 0.1  # ... only if its fitted cost is then within 10 % of the best's final fit


def gain(prob: Problem, model: Fit, base: Fit) -> Gain:
    """``model``'s gain over ``base`` on the fitted part (BIC) and on the held-out part (chi^2)."""
    v = prob.var_white
    bic_model, bic_base = model.score - model.ssr_heldout_deg2 / v, base.score - base.ssr_heldout_deg2 / v
    return Gain(bic_base - bic_model, (base.ssr_heldout_deg2 - model.ssr_heldout_deg2) / v,
                math.sqrt(model.ssr_heldout_deg2 / max(base.ssr_heldout_deg2, 1e-300)))


def pair_gain(prob: Problem, fits: dict[tuple[str, ...], Fit], pair: tuple[str, ...]) -> Gain:
    """A pair's gain over each of its singles: the least of the two (what its weaker effect adds to the other)."""
    gains = [gain(prob, fits[pair], fits[(e,)]) for e in pair]
    return Gain(min(g.bic for g in gains), min(g.heldout for g in gains), max(g.heldout_ratio for g in gains))


def own_lag(effects) -> bool:
    """Whether a model with these effects fits the whole delay itself (then no sensor lag is profiled)."""
    return any(CANDIDATES[e].absorbs_sensor_lag for e in effects)


def best_lag(t_s: np.ndarray, theta_deg: np.ndarray, meas_deg: np.ndarray, lag_max_s: float,
             counted: np.ndarray | None = None) -> float:
    """The measurement lag in [0, lag_max_s] that best aligns theta with meas (Gauss-Newton on the shift), over
    the samples ``counted`` (1; 0: left out) or all."""
    lag = 0.0
    for _ in range(4):
        th = delayed(t_s, theta_deg, lag) if lag > 0 else theta_deg
        d = np.gradient(th, t_s) * (1.0 if counted is None else counted)
        dd = float(d @ d)
        if dd <= 0.0:
            break
        new = min(max(lag - float((meas_deg - th) @ d) / dd, 0.0), lag_max_s)
        done = abs(new - lag) < 1e-5
        lag = new
        if done:
            break
    return lag


class Problem:
    """The recording and the leg, with a schedule for the fitted part and one for the whole."""

    def __init__(self, leg: LegParams, t_s, pw_q_us, pw_h_us, measured_deg, noise: NoiseFloor, filter_kind: str,
                 left_out: np.ndarray | None = None, pinned: set[str] = frozenset()):
        self.leg = leg
        self.measured = np.asarray(measured_deg, float)
        self.n = self.measured.size
        # 1 at each sample every fit counts, 0 at those ``left_out`` (an unstimulated movement: no model's to fit)
        self.counted = np.ones(self.n) if left_out is None else np.where(left_out, 0.0, 1.0)
        self.n_fit = int(round((1.0 - HELDOUT_FRACTION) * (self.n - 1))) + 1
        self.sched_all = schedule(leg, t_s, pw_q_us, pw_h_us, max_step_s=SCORE_STEP_S)
        self.sched_fit = schedule(leg, t_s[: self.n_fit], pw_q_us[: self.n_fit], pw_h_us[: self.n_fit])
        self.var_white = noise.white_deg**2
        self.n_eval = 0
        self.t = np.asarray(t_s, float)
        self.pw_q_us, self.pw_h_us = np.asarray(pw_q_us, float), np.asarray(pw_h_us, float)
        fs = (self.n - 1) / (self.t[-1] - self.t[0])
        self.filter_kind = filter_kind
        self.sensor_lag_s = filter_lag_s(filter_kind, fs)  # what the filter, as read, delays the angle by
        self.lag_max_s = SENSOR_LAG_MARGIN * causal_lag_s(fs)  # profiled in every model without a delay
        self.last_lags = np.zeros(0)
        self.pulls_hamstrings = bool(np.any(np.asarray(pw_h_us) > 0))  # form switches (``choice``) are tried
        # the candidates this recording can show (a hamstrings' effect needs hamstring stimulation; one that the
        # recording pinned before the fit, ``pinned``, is not tried again)
        self.candidates = [e for e, c in CANDIDATES.items()
                           if c.fitted and (self.pulls_hamstrings or not c.needs_hamstrings) and e not in pinned]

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
                if own_lag(eff):
                    continue
                lags[b] = best_lag(self.t[:nf], theta[b, :nf], self.measured[:nf], self.lag_max_s, self.counted[:nf])
                if lags[b] > 0:
                    n = theta.shape[1]
                    theta[b] = delayed(self.t[:n], theta[b], lags[b])
        self.last_lags = lags
        return theta, mu

    def finish(self, effects: tuple[str, ...], params: EffectSet, n_eval: int = 0) -> Fit:
        theta, mu = self.run([params], self.sched_all)
        r = (self.measured - theta[0]) * self.counted
        ssr_fit = float(r[: self.n_fit] @ r[: self.n_fit])
        ssr_held = float(r[self.n_fit:] @ r[self.n_fit:])
        k = (sum(len(CANDIDATES[e].names) for e in effects) + len(self.choices(effects))
             + (self.lag_max_s > 0 and not own_lag(effects)))
        score = (ssr_fit + ssr_held) / self.var_white + k * math.log(self.n_fit)
        delivered_s = delivered_activation_s(kernel_inputs(self.leg, params).leg, self.sched_all.pw_q_pulses_us)
        return Fit(effects, params, theta[0], mu[0], ssr_fit, ssr_held, score, n_eval, float(self.last_lags[0]),
                   self.sensor_lag_s, float(self.t[-1] - self.t[0]),
                   float(delivered_s[-1]) if delivered_s.size else 0.0)


def _to_set(effects: tuple[str, ...], z: np.ndarray, fixed: EffectSet | None = None) -> EffectSet:
    out, i = {}, 0
    for e in effects:
        names = CANDIDATES[e].names
        out[e] = {n: float(v) for n, v in zip(names, z[i:i + len(names)])} | (fixed or {}).get(e, {})
        i += len(names)
    return out


def fit_effects(prob: Problem, effects: tuple[str, ...], starts: list[np.ndarray] | None = None,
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


def _fit_continuous(prob: Problem, effects: tuple[str, ...], starts: list[np.ndarray] | None, fixed: EffectSet,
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
    meas, counted = prob.measured[: prob.n_fit], prob.counted[: prob.n_fit]
    theta, _ = prob.run([_to_set(effects, z, fixed) for z in starts], prob.sched_fit)
    ssr = (((theta - meas) * counted) ** 2).sum(axis=1)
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
        return (th[0] - meas) * counted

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
    fit = prob.finish(effects, _to_set(effects, sol.x, fixed), prob.n_eval - n0)
    fit.intervals = _intervals(effects, sol, lo.size)
    return fit


def _intervals(effects: tuple[str, ...], sol, n_par: int) -> dict[str, dict[str, tuple[float, float]]]:
    """95 % intervals of a fit's parameters from its Jacobian on the fitted part, the residual variance
    inflated by the residual's integrated autocorrelation time (its samples are not independent)."""
    n_res = sol.fun.size
    var = 2.0 * sol.cost / max(n_res - n_par, 1) * autocorrelation_time([sol.fun])
    sd = np.sqrt(np.clip(np.diag(np.linalg.pinv(sol.jac.T @ sol.jac)) * var, 0.0, None))
    out, i = {}, 0
    for e in effects:
        out[e] = {}
        for n in CANDIDATES[e].names:
            out[e][n] = (float(sol.x[i] - 1.96 * sd[i]), float(sol.x[i] + 1.96 * sd[i]))
            i += 1
    return out


def _vector(fit: Fit) -> np.ndarray:
    return np.array([fit.params[e][n] for e in fit.effects for n in CANDIDATES[e].names])


def fit_pairs(prob: Problem, fits: dict[tuple[str, ...], Fit], anchors: list[str]) -> tuple[str, ...] | None:
    """Fit every pair that contains an anchor (the best singles), each started from the anchor's fit
    combined with the other effect's own fit or grid; returns the best pair (fits are added to ``fits``).
    A pair still above ``PAIR_GIVE_UP_RATIO`` x the best pair so far after the probe steps stops there
    (its score is then that of a partial fit). A form switch keeps the setting its single fit chose; only
    the best pair is then refitted with the other setting too (from the pair's own fit), and keeps the
    better by score."""
    order = prob.candidates
    switches = {e: {CANDIDATES[e].choice: fits[(e,)].params[e][CANDIDATES[e].choice]}
                for e in order if prob.choices((e,))}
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
