"""Discovery of a missing joint torque (SPEC §6 ``discovered``): when structure remains that no effect of the
vocabulary explains, the form of what is missing, found from the residual.

The steps: the recorded angle, aligned by the model's sensor lag and smoothed (Savitzky-Golay), gives the
knee's motion, along which each term of a library (``LIBRARY``, forms of ``fes_gym.model.terms``) is sized.
Each term is then added, small, to the corrected model in one batch of kernel runs: what it does to the
angle of the fitted part is that term's column, and the residual is regressed on these columns (the inverse
problem linearised about the corrected model: a torque-space regression on inverse dynamics, tried first,
was swamped by the model's muscle forces, which follow the model's trajectory, not the recorded one). The
regression is sparse: sequentially thresholded least squares (STLSQ, as PySINDy) along a path of
thresholds. Each support of at most ``N_TERMS`` terms is refitted in the full model (the kernel carries the
terms; thresholds, limits and the Coulomb smoothing free), with the vocabulary's effects held as fitted and
the sensor lag profiled; terms whose interval holds 0 are dropped and the rest refitted. The support of
lowest BIC on the fitted part wins if it beats the model without terms, on the named model or on the nominal
one (an effect chosen only to make up for the missing torque then goes). Intervals are 95 % from the
refit's Jacobian, in the chi^2 unit of the selection (white-noise equivalent), so they hold only as far as
the noise is white and the form right.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from fes_gym.diagnose.models import delayed, joint_states, simulate_effects
from fes_gym.diagnose.results import Fit
from fes_gym.diagnose.selection import Problem, best_lag, own_lag
from fes_gym.kernels import N_TERMS
from fes_gym.model.layout import FCM, QUAD, THETA0
from fes_gym.model.terms import (
    TERM_ACT_ANGLE,
    TERM_ACT_VELOCITY,
    TERM_ANGLE,
    TERM_COULOMB,
    TERM_EXTENSION_ABOVE,
    TERM_EXTENSION_EXP,
    TERM_EXTENSION_STOP,
    TERM_FLEXION_ABOVE,
    TERM_LEN,
    TERM_VELOCITY,
    term_column,
)

SMOOTH_S = 0.11  # Savitzky-Golay window (cubic): passes the knee's swing (< 3 Hz), not the noise above 10 Hz
THRESHOLDS_RAD_S = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0)  # the one-sided velocity terms' v0
STOPS_DEG = (5.0, 10.0, 15.0, 20.0, 30.0, 45.0, 60.0)  # the end-stop terms' limits (deg from full extension)
COULOMB_RAD_S = 0.05  # the sign of velocity smoothed over this speed
STOP_EXP_RAD = 0.1  # the exponential stiffening's width toward full extension
# the library: (form, parameter, kind); kind is what the benchmark checks the truth against
LIBRARY = ([(TERM_ANGLE, 0.0, "angle"), (TERM_VELOCITY, 0.0, "velocity")]
           + [(TERM_EXTENSION_ABOVE, v, "velocity") for v in THRESHOLDS_RAD_S]
           + [(TERM_FLEXION_ABOVE, v, "velocity") for v in THRESHOLDS_RAD_S]
           + [(TERM_COULOMB, COULOMB_RAD_S, "friction")]
           + [(TERM_EXTENSION_STOP, math.radians(d), "angle") for d in STOPS_DEG]
           + [(TERM_EXTENSION_EXP, STOP_EXP_RAD, "angle"), (TERM_ACT_ANGLE, 0.0, "activation"),
              (TERM_ACT_VELOCITY, 0.0, "activation")])
# forms whose parameter the refit frees, within these bounds: a threshold or smoothing (rad/s), a limit (rad)
FREE_PARAMETER = {TERM_EXTENSION_ABOVE: (0.0, 5.0), TERM_FLEXION_ABOVE: (0.0, 5.0), TERM_EXTENSION_STOP: (0.0, 1.3),
                  TERM_COULOMB: (0.005, 0.5)}
STLSQ_PATH = np.geomspace(0.01, 0.5, 12)  # thresholds on standardised coefficients (share of the torque's std)
STLSQ_ITER = 10
PROBE_NM = 0.3  # a term's size when its effect on the angle is probed (N m RMS): small, above the roundoff
REFIT_NFEV = 40
PROBE_MAX = 20.0  # ... at most this coefficient: a velocity feedback far stiffer is unstable at the fit's RK4 step
UNSTABLE_DEG = 1e3
ACTIVE_RMS = 1e-3  # a term of smaller RMS along the recorded motion (its unit) is never active: not probed
RIDGE = 1e-6  # relative ridge: collinear terms (neighbouring thresholds) stay solvable


def term_label(form: float, param: float) -> str:
    """A term as a formula (theta, theta_r in rad, omega in rad/s, a the quadriceps' activation)."""
    return {TERM_ANGLE: "theta_r", TERM_VELOCITY: "omega", TERM_EXTENSION_ABOVE: f"max(-omega - {param:.3g}, 0)",
            TERM_FLEXION_ABOVE: f"max(omega - {param:.3g}, 0)", TERM_COULOMB: f"tanh(omega / {param:.3g})",
            TERM_EXTENSION_STOP: f"max({param:.3g} - theta, 0)", TERM_EXTENSION_EXP: f"exp(-theta / {param:g})",
            TERM_ACT_ANGLE: "a * theta_r", TERM_ACT_VELOCITY: "a * omega"}[form]


@dataclass
class Discovered:
    """SPEC §6 ``discovered``: the terms (form, parameter as refitted, kind), their coefficients (N m per
    unit of the term) with 95 % intervals, NRMSD (%) of the model with them on the fitted and held-out parts,
    that model's angle (deg) and the vocabulary's effects it keeps."""

    terms: list[tuple[float, float, str]]
    coefficients: np.ndarray
    ci95: np.ndarray
    fit_nrmsd_pct: float
    heldout_nrmsd_pct: float
    theta_deg: np.ndarray
    with_effects: list[str]  # the vocabulary's effects (as fitted) the terms are added to
    elapsed_s: float = 0.0  # CPU time of the discovery

    @property
    def kinds(self) -> list[str]:
        return [k for _, _, k in self.terms]

    def formula(self) -> str:
        """tau (N m, toward flexion) = sum of coefficient x term."""
        parts = [f"{c:+.3g} * {term_label(f, q)}" for (f, q, _), c in zip(self.terms, self.coefficients)]
        return "tau_nm = " + " ".join(parts).lstrip("+")

    def words(self) -> str:
        return "; ".join(term_words(f, q, c) for (f, q, _), c in zip(self.terms, self.coefficients))

    def to_json(self) -> dict:
        return {"terms": [term_words(f, q, c) for (f, q, _), c in zip(self.terms, self.coefficients)],
                "formula": self.formula(),
                "coefficients": {term_label(f, q): [round(float(c), 4), round(float(lo), 4), round(float(hi), 4)]
                                 for (f, q, _), c, (lo, hi) in zip(self.terms, self.coefficients, self.ci95)},
                "kinds": self.kinds, "with_effects": self.with_effects, "fit_nrmsd_pct": self.fit_nrmsd_pct,
                "heldout_nrmsd_pct": self.heldout_nrmsd_pct, "elapsed_s": round(self.elapsed_s, 2)}


def stlsq(a: np.ndarray, y: np.ndarray, threshold: float) -> np.ndarray:
    """Sequentially thresholded least squares on standardised columns: coefficients (in a's units) whose
    standardised size stays below ``threshold`` x std(y) are zeroed and the rest refitted, until stable."""
    scale = a.std(axis=0)
    scale[scale == 0] = 1.0
    z = a / scale
    y_sd = max(float(y.std()), 1e-12)
    keep = np.ones(a.shape[1], bool)
    coef = np.zeros(a.shape[1])
    for _ in range(STLSQ_ITER):
        coef[:] = 0.0
        if keep.any():
            zk = z[:, keep]
            coef[keep] = np.linalg.solve(zk.T @ zk + RIDGE * len(y) * np.eye(zk.shape[1]), zk.T @ y)
        new = keep & (np.abs(coef) >= threshold * y_sd)
        if np.array_equal(new, keep):
            break
        keep = new
    return np.where(keep, coef, 0.0) / scale


def _kinematics(prob: Problem, final: Fit) -> tuple[np.ndarray, np.ndarray]:
    """The recorded angle (rad) aligned with the model (its sensor lag taken off), smoothed, and its velocity."""
    t = prob.t
    meas = np.interp(t + final.lag_s, t, prob.measured) if final.lag_s > 0 else prob.measured
    fs = (t.size - 1) / (t[-1] - t[0])
    win = 2 * int(round(SMOOTH_S * fs / 2)) + 1
    return tuple(savgol_filter(np.radians(meas), win, 3, deriv=d, delta=1.0 / fs) for d in (0, 1))


def library_matrix(th: np.ndarray, om: np.ndarray, act: np.ndarray, theta0: float) -> np.ndarray:
    """Every term of ``LIBRARY`` at every sample, shape (n, len(LIBRARY))."""
    out = np.empty((th.size, len(LIBRARY)))
    for j, (form, param, _) in enumerate(LIBRARY):
        col = np.empty(th.size)
        term_column(form, param, th, om, act, theta0, col)
        out[:, j] = col
    return out


def sensitivities(prob: Problem, final: Fit) -> tuple[np.ndarray, np.ndarray]:
    """What each term of ``LIBRARY`` does to the fitted part's angle (deg per unit coefficient), shape
    (n_fit, len(LIBRARY)), by one batch of runs with each term at a small size (PROBE_NM RMS along the recorded
    motion), and the residual of the corrected model there: the missing torque's terms are then a linear
    regression (the inverse problem linearised about the corrected model)."""
    states, k = joint_states(prob.leg, prob.sched_all, final.params)
    th, om = _kinematics(prob, final)
    act = states[:, 2] / k.leg.to_array()[QUAD + FCM]
    theta0 = float(k.leg.to_array()[THETA0])
    a = library_matrix(th, om, act, theta0)
    rms = np.sqrt(np.mean(a**2, axis=0))
    active = rms > ACTIVE_RMS
    # each probed with the sign that opposes the motion (or restores toward rest): a probe that drives it can run away
    along_v, along_rest = om @ a, (theta0 - th) @ a
    by_speed = np.abs(along_v) * np.std(th) > np.abs(along_rest) * np.std(om)
    sign = np.where(by_speed, -np.sign(along_v), np.sign(along_rest))
    eps = np.where(sign == 0, 1.0, sign) * np.minimum(PROBE_NM / np.where(active, rms, 1.0), PROBE_MAX)
    probes = [([LIBRARY[j][:2]], eps[j:j + 1] * active[j]) for j in range(eps.size)]
    theta = _angles(prob, final, prob.sched_fit, [([], np.zeros(0)), *probes])
    counted = prob.counted[: prob.n_fit]  # the samples left out of every fit weigh nothing here either
    return (theta[1:] - theta[0]).T / eps * counted[:, None], (prob.measured[: prob.n_fit] - theta[0]) * counted


def supports(a: np.ndarray, y: np.ndarray) -> list[tuple[tuple[int, ...], np.ndarray]]:
    """The distinct sparse supports of at most N_TERMS terms along the STLSQ path, with their coefficients."""
    seen: dict[tuple[int, ...], np.ndarray] = {}
    for thr in STLSQ_PATH:
        coef = stlsq(a, y, thr)
        sup = tuple(int(i) for i in np.flatnonzero(coef))
        if 0 < len(sup) <= N_TERMS and sup not in seen:
            seen[sup] = coef[list(sup)]
    return list(seen.items())


Terms = list[tuple[float, float]]  # (form, parameter) of each term of a model


def _slots(terms: Terms, coef: np.ndarray) -> np.ndarray:
    """The kernel's term slots for these terms with these coefficients."""
    s = np.zeros(N_TERMS * TERM_LEN)
    for k, ((form, param), c) in enumerate(zip(terms, coef)):
        s[k * TERM_LEN: (k + 1) * TERM_LEN] = (form, c, param)
    return s


def _angles(prob: Problem, final: Fit, sched, models: list[tuple[Terms, np.ndarray]]) -> np.ndarray:
    """The corrected model's angle (deg) with each (terms, coefficients) added, and a sensor lag: profiled on the
    fitted part as every model's is (``selection``), none for a model with its own delay."""
    theta, _ = simulate_effects(prob.leg, sched, [final.params] * len(models),
                                terms=np.array([_slots(terms, c) for terms, c in models]))
    if prob.lag_max_s > 0 and not own_lag(final.effects):
        nf = min(prob.n_fit, theta.shape[1])
        for b, row in enumerate(theta):
            if not np.all(np.abs(row) < UNSTABLE_DEG):
                continue  # a run-away model: no lag aligns it
            lag = best_lag(prob.t[:nf], row[:nf], prob.measured[:nf], prob.lag_max_s, prob.counted[:nf])
            theta[b] = delayed(sched.t_s, row, lag) if lag > 0 else row
    return theta


def refit(prob: Problem, final: Fit, sup: tuple[int, ...],
          coef0: np.ndarray) -> tuple[Terms, np.ndarray, np.ndarray, float]:
    """The support's coefficients, and the parameters of its forms in ``FREE_PARAMETER``, fitted on the angle of
    the fitted part (the effects held as fitted): the terms, their coefficients, their 95 % intervals and the
    fitted part's SSR (deg^2)."""
    meas, counted = prob.measured[: prob.n_fit], prob.counted[: prob.n_fit]
    forms = [LIBRARY[i][0] for i in sup]
    free = [k for k, f in enumerate(forms) if f in FREE_PARAMETER]
    scale = np.maximum(np.abs(coef0), 1e-3)
    n = len(sup)

    def terms_of(z: np.ndarray) -> Terms:
        params = [LIBRARY[i][1] for i in sup]
        for j, k in enumerate(free):
            params[k] = float(z[n + j])
        return list(zip(forms, params))

    z0 = np.concatenate([np.ones(n), [LIBRARY[sup[k]][1] for k in free]])
    lo = np.concatenate([np.full(n, -np.inf), [FREE_PARAMETER[forms[k]][0] for k in free]])
    hi = np.concatenate([np.full(n, np.inf), [FREE_PARAMETER[forms[k]][1] for k in free]])
    def resid(z: np.ndarray) -> np.ndarray:
        r = (_angles(prob, final, prob.sched_fit, [(terms_of(z), z[:n] * scale)])[0] - meas) * counted
        return np.clip(np.nan_to_num(r, nan=UNSTABLE_DEG), -UNSTABLE_DEG, UNSTABLE_DEG)  # a run-away model: far off

    sol = least_squares(resid, z0, bounds=(lo, hi), diff_step=1e-3, xtol=1e-4, ftol=1e-4, max_nfev=REFIT_NFEV)
    var = max(prob.var_white, 2.0 * sol.cost / max(meas.size - z0.size, 1))
    return terms_of(sol.x), sol.x[:n] * scale, _interval(sol, scale, n, var), 2.0 * sol.cost


def _interval(sol, scale: np.ndarray, n: int, var_deg2: float) -> np.ndarray:
    """95 % intervals of the first n (scaled) unknowns from the fit's Jacobian (the residual's variance given)."""
    jac = sol.jac.copy()
    jac[:, :n] /= scale
    try:
        sd = np.sqrt(np.maximum(np.diag(var_deg2 * np.linalg.pinv(jac.T @ jac))[:n], 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(n, np.inf)
    coef = sol.x[:n] * scale
    return np.column_stack([coef - 1.96 * sd, coef + 1.96 * sd])


def _best_terms(prob: Problem, base: Fit) -> tuple[float, list, np.ndarray, np.ndarray] | None:
    """On the corrected model ``base``: each STLSQ support refitted (and again without the terms whose interval
    holds 0); the BIC (its effects' parameters and the terms', on the fitted part), terms (largest effect on the
    angle first), coefficients and intervals of the best, None if none beats ``base``."""
    var, nf = prob.var_white, prob.n_fit
    k_base = sum(len(v) for v in base.params.values()) * math.log(nf)
    best, best_bic = None, base.ssr_fit_deg2 / var + k_base
    sens, resid = sensitivities(prob, base)
    queue = dict(sorted(supports(sens, resid), key=lambda s: len(s[0])))
    done = set()
    while queue:
        sup, coef0 = queue.popitem()
        done.add(sup)
        terms, coef, ci, ssr = refit(prob, base, sup, coef0)
        n_free = len(sup) + sum(LIBRARY[i][0] in FREE_PARAMETER for i in sup)
        bic = ssr / var + n_free * math.log(nf) + k_base
        if bic < best_bic:
            order = np.argsort(-np.abs(coef) * np.std(sens[:, list(sup)], axis=0))
            best, best_bic = ([(*terms[k], LIBRARY[sup[k]][2]) for k in order], coef[order], ci[order]), bic
        held = [k for k in range(len(sup)) if not ci[k, 0] <= 0.0 <= ci[k, 1]]
        if 0 < len(held) < len(sup) and tuple(sup[k] for k in held) not in done:
            queue[tuple(sup[k] for k in held)] = coef[held]
    return None if best is None else (best_bic, *best)


def discover(prob: Problem, bases: list[Fit], nrmsd_parts) -> Discovered | None:
    """The missing torque's terms, found on each corrected model of ``bases`` (the one named, and the nominal:
    an effect chosen only to make up for the missing torque is then dropped), the best by BIC; with the base
    it was found on (``with_effects``). None when no support beats its base. ``nrmsd_parts(theta_deg)`` gives
    (fitted, held-out) NRMSD (%)."""
    t0 = time.process_time()
    found = [(r, base) for base in bases if (r := _best_terms(prob, base))]
    if not found:
        return None
    (_, terms, coef, ci), base = min(found, key=lambda x: x[0][0])
    theta = _angles(prob, base, prob.sched_all, [([(f, q) for f, q, _ in terms], coef)])[0]
    return Discovered(terms, coef, ci, *nrmsd_parts(theta), theta, list(base.effects), time.process_time() - t0)


def term_words(form: float, param: float, coef: float) -> str:
    """One term with its coefficient, in words (positive torque: toward flexion)."""
    if form in (TERM_EXTENSION_ABOVE, TERM_FLEXION_ABOVE):
        motion = "extension" if form == TERM_EXTENSION_ABOVE else "flexion"
        resists = (coef > 0) == (form == TERM_EXTENSION_ABOVE)
        return (f"a torque {'resisting' if resists else 'driving'} fast {motion}, about {abs(coef):.2f} N m s/rad "
                f"x (v - v0) above v0 = {param:.2f} rad/s")
    if form == TERM_COULOMB:
        return (f"a friction torque of about {abs(coef):.2f} N m {'opposing' if coef < 0 else 'along'} the motion "
                "whatever its speed (Coulomb)")
    if form == TERM_EXTENSION_STOP:
        return (f"an end stop: a torque {'toward flexion' if coef > 0 else 'toward extension'} of about "
                f"{abs(coef):.1f} N m/rad beyond {math.degrees(param):.0f} deg from full extension")
    if form == TERM_EXTENSION_EXP:
        return f"a stiffening toward full extension, about {coef:.2f} N m x exp(-theta / {param:g} rad)"
    if form in (TERM_ACT_ANGLE, TERM_ACT_VELOCITY):
        what = "extension from rest" if form == TERM_ACT_ANGLE else "velocity"
        return f"a torque proportional to the quadriceps' activation x {what}, about {coef:.2f} N m per unit"
    what = "extension from rest (a stiffness)" if form == TERM_ANGLE else "velocity (a viscosity)"
    return f"a torque proportional to {what}, about {coef:.2f} N m per rad{'/s' if form == TERM_VELOCITY else ''}"


def discovered_words(found: Discovered | None, before_pct: tuple[float, float]) -> str:
    """The discovery in a sentence: what torque is missing, and how much better the model predicts with it."""
    if found is None:
        return " No term of the discovery's library (angle, velocity, velocity above a threshold, Coulomb friction, " \
               "end stop, activation) improves the prediction: the missing physics is of another form."
    words = found.words()
    return (f" The residual shows {words}, that no effect of the vocabulary describes: with it the held-out "
            f"NRMSD goes from {before_pct[1]:.2f} % to {found.heldout_nrmsd_pct:.2f} % "
            f"(fitted part {before_pct[0]:.2f} % to {found.fit_nrmsd_pct:.2f} %).")
