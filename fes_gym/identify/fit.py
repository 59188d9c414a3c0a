"""The fit itself: a coarse start, least squares with 95 % intervals, parameters held where the recordings cannot
pin them (the package docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from fes_gym.criteria import nrmsd
from fes_gym.errors import InputError
from fes_gym.identify.legs import (
    as_recording,
    leg_notes,
    leg_with,
    model_angle,
    recording_names,
    reference_currents,
    rest_offset_deg,
    rest_rms_deg,
    stimulates,
    template_values,
)
from fes_gym.identify.parameters import (
    ADDITIVE,
    CORRELATION_REPORTED,
    FD_STEP,
    FORCE_GRID,
    MIN_SWING_DEG,
    MIN_SWINGS,
    MUSCLES,
    WHY_INERTIA,
    at_bound,
    muscle_parameters,
    parameters_for,
)
from fes_gym.identify.result import IdentifyError, IdentifyResult
from fes_gym.io import (
    Protocol,
    measured_samples,
    metadata_frequency_hz,
    recording_currents,
)
from fes_gym.model import LegParams
from fes_gym.model.muscles import MuscleModel, muscle_model_of, with_muscle_model
from fes_gym.noise import measure_rest_noise, noise_floor_deg
from fes_gym.subjects import load_subject
from fes_gym.swings import add_model, amplitude_trend, find_free_swings, joint_from_swings


def free_swings(recs: list[Protocol]) -> list[list]:
    """Each recording's free swings (``swings.find_free_swings``), found once for the joint and the report."""
    return [find_free_swings(rec, name).swings for rec, name in zip(recs, recording_names(recs))]


def _joint_from_swings(base: LegParams, found: list[list]) -> tuple[dict[str, float], str] | None:
    """K and B from the recordings' free swings (``free_swings``) of at least ``MIN_SWING_DEG``
    (``swings.joint_from_swings``, the inertia kept from anthropometry), when there are ``MIN_SWINGS`` of them;
    None otherwise (the fit then takes K and B from the whole recordings, where the muscles' relaxation trades
    with the damping)."""
    swings = [s for each in found for s in each if s.measured.amplitude_deg >= MIN_SWING_DEG]
    if len(swings) < MIN_SWINGS:
        return None
    est = joint_from_swings(swings, base)
    why = (f"from the recordings' {len(swings)} free swings of {MIN_SWING_DEG:g} deg or more (measured "
           f"{est.measured_hz:.3g} Hz, damping ratio {est.measured_damping_ratio:.3g}; the leg swings them at "
           f"{est.model_hz:.3g} Hz, {est.model_damping_ratio:.3g}), with the inertia held: held there")
    return {"static_torque_nm": est.static_torque_nm, "viscosity_nms": est.viscosity_nms}, why


def _initial_fixed(recs: list[Protocol], model: MuscleModel) -> dict[str, str]:
    fixed = {"inertia_kgm2": WHY_INERTIA}
    currents = [recording_currents(r) for r in recs]
    for m in MUSCLES:
        if not any(stimulates(r, m) for r in recs):
            for k in muscle_parameters(model):
                fixed[f"{m}.{k}"] = f"the {m} is not stimulated in any recording: held at the template's value"
            continue
        levels = {c[m] for c, r in zip(currents, recs) if stimulates(r, m) and c[m] is not None}
        if len(levels) < 2:
            held = "one current" if levels else "no current"
            fixed[f"{m}.current_exponent"] = (f"the recordings hold {held} for the {m}: recruitment scaled by the "
                                              "charge per pulse (plausible value)")
    return fixed


class _Problem:
    """The weighted residual of all recordings as a function of the free parameters, in scaled units."""

    def __init__(self, template, values, free, recs, reference_ma, progress):
        self.template, self.base, self.free, self.recs = template, dict(values), list(free), recs
        self.reference_ma, self.progress = reference_ma, progress
        self.table = parameters_for(template)
        self.shift = np.array([ADDITIVE.get(n, 0.0) for n in self.free])
        self.scale = np.array([ADDITIVE.get(n) or abs(values[n]) or 1.0 for n in self.free])
        self.masks = [measured_samples(r) for r in recs]
        self.weights = [1.0 / (np.ptp(r.knee_angle_deg[k]) * math.sqrt(k.sum())) for r, k in zip(recs, self.masks)]
        self.nfev = 0
        self._cache: tuple[bytes, np.ndarray] | None = None

    def values(self, u: np.ndarray) -> dict[str, float]:
        v = dict(self.base)
        v.update({n: float(x) for n, x in zip(self.free, u * self.scale - self.shift)})
        return v

    def to_u(self, values: dict[str, float]) -> np.ndarray:
        return np.array([(values[n] + s) / c for n, s, c in zip(self.free, self.shift, self.scale)])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.array([(self.table[n][1] + s) / c for n, s, c in zip(self.free, self.shift, self.scale)])
        hi = np.array([(self.table[n][2] + s) / c for n, s, c in zip(self.free, self.shift, self.scale)])
        return lo, hi

    def residual(self, u: np.ndarray) -> np.ndarray:
        key = u.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        v = self.values(u)
        parts = [w * (model_angle(self.template, v, r, self.reference_ma) - r.knee_angle_deg)[k]
                 for w, r, k in zip(self.weights, self.recs, self.masks)]
        res = np.concatenate(parts)
        if not np.all(np.isfinite(res)):
            res = np.full_like(res, 1e3)  # a diverged simulation: far worse than any real fit
        self.nfev += 1
        self._cache = (key, res)
        if self.progress and self.nfev % 50 == 0:
            self.progress(f"{self.nfev} simulations, NRMSD {100 * math.sqrt(np.sum(res ** 2) / len(self.recs)):.2f} %")
        return res

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        r0 = self.residual(u)
        lo, hi = self.bounds()
        jac = np.empty((r0.size, u.size))
        for k in range(u.size):
            step = FD_STEP if u[k] + FD_STEP <= hi[k] else -FD_STEP
            uk = u.copy()
            uk[k] += step
            jac[:, k] = (self.residual(uk) - r0) / step
        return jac


def autocorrelation_time(parts: list[np.ndarray]) -> float:
    """Integrated autocorrelation time of the residuals (samples), sample-weighted over recordings;
    the sum stops at the first lag whose autocorrelation falls below 0.05 (Sokal-style window)."""
    taus, sizes = [], []
    for r in parts:
        r = r - r.mean()
        n = r.size
        spec = np.fft.rfft(r, 2 * n)
        acf = np.fft.irfft(spec * np.conj(spec))[:n]
        if acf[0] <= 0:
            continue
        rho = acf / acf[0]
        below = np.flatnonzero(rho < 0.05)
        stop = int(below[0]) if below.size else n
        taus.append(max(1.0, 1.0 + 2.0 * float(np.sum(rho[1:stop]))))
        sizes.append(n)
    return float(np.average(taus, weights=sizes)) if taus else 1.0


def _intervals(prob: _Problem, sol) -> tuple[dict, np.ndarray, float]:
    """95 % intervals (natural units) and the correlation matrix of the free parameters at the optimum."""
    jac = sol.jac
    n_res, n_par = jac.shape
    s2 = 2.0 * sol.cost / max(n_res - n_par, 1)
    sizes = np.cumsum([k.sum() for k in prob.masks])[:-1]
    tau = autocorrelation_time(np.split(sol.fun, sizes))
    cov_u = np.linalg.pinv(jac.T @ jac) * s2 * tau
    sd_u = np.sqrt(np.clip(np.diag(cov_u), 0.0, None))
    values = prob.values(sol.x)
    ci = {}
    for k, name in enumerate(prob.free):
        half = 1.96 * sd_u[k] * prob.scale[k]
        ci[name] = (values[name] - half, values[name] + half)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_u / np.outer(sd_u, sd_u)
    return ci, np.clip(np.nan_to_num(corr, nan=0.0), -1.0, 1.0), tau  # a zero variance: no correlation


def _fit_round(prob: _Problem, start: dict[str, float]):
    lo, hi = prob.bounds()
    u0 = np.clip(prob.to_u(start), lo + 1e-9, hi - 1e-9)
    return least_squares(prob.residual, u0, jac=prob.jacobian, bounds=(lo, hi), method="trf",
                         x_scale=1.0, xtol=1e-6, ftol=1e-8, gtol=1e-8, max_nfev=60)


def _unpinned(ci: dict, values: dict, template: dict, fixed: dict, corr: np.ndarray,
              free: list[str]) -> tuple[str, str] | None:
    """The free parameter whose interval is widest against its value, when wider than it (else None), and
    why it is held, naming the parameter it trades off with most."""
    worst, worst_ratio = None, 1.0
    for name, (lo, hi) in ci.items():
        if name in fixed or name in ADDITIVE:
            continue
        ratio = (hi - lo) / max(abs(values[name]), 1e-12)
        if not math.isfinite(ratio) or ratio > worst_ratio:
            worst, worst_ratio = name, ratio if math.isfinite(ratio) else math.inf
    if worst is None:
        return None
    lo, hi = ci[worst]
    k = free.index(worst)
    others = [j for j in range(len(free)) if j != k]
    partner = max(others, key=lambda j: abs(corr[k, j])) if others else None
    trade = f" (r = {corr[k, partner]:+.2f} with {free[partner]})" if partner is not None else ""
    why = (f"95 % interval [{lo:.4g}, {hi:.4g}] is wider than the fitted value {values[worst]:.4g}: the recordings "
           f"cannot pin it{trade}, so it is held at the template's value {template[worst]:.4g}")
    if not lo <= template[worst] <= hi:
        why += " (outside that interval: the recordings disagree with the template there, see the warnings)"
    return worst, why


def _check_recordings(recs: list[Protocol]) -> float:
    """Refuse what cannot be fitted; return the common stimulation frequency (Hz) or nan if none is recorded."""
    if not recs:
        raise IdentifyError("no recordings given")
    freqs = set()
    for r in recs:
        if r.knee_angle_deg is None:
            raise IdentifyError(f"{r.path}: no 'knee_angle_deg' values: identification needs the measured angle")
        if np.ptp(r.knee_angle_deg) <= 0:
            raise IdentifyError(f"{r.path}: the knee angle never moves: nothing to identify from")
        if not ((r.pw_q_us > 0).any() or (r.pw_h_us > 0).any()):
            raise IdentifyError(f"{r.path}: no pulse delivered (every PW is 0): nothing to identify from")
        try:  # out of SPEC 1's range, 0 Hz divided by zero and -50 Hz left no pulse
            freq = metadata_frequency_hz(r.path, r.metadata)
        except InputError as exc:
            raise IdentifyError(str(exc)) from None
        if freq is not None:
            freqs.add(freq)
    if len(freqs) > 1:
        raise IdentifyError(f"recordings at different stimulation frequencies ({sorted(freqs)} Hz): identify one leg "
                            "per frequency")
    return freqs.pop() if freqs else math.nan


def _first_part(rec: Protocol, progress=None) -> Protocol:
    """A recording longer than the diagnosis reads whole is fitted on the same first part
    (``diagnose.long.analysed_samples``: time and memory bounded by that part, not by the hours of a log); the
    cut is said through ``progress`` and in the recording's metadata (``analysed_s``)."""
    from fes_gym.diagnose.long import analysed_samples  # imported here: the diagnosis builds on this module

    name = Path(rec.path).name if rec.path else "recording"
    n = analysed_samples(rec.t_s, progress and (lambda line: progress(f"{name}: {line}")))
    if n == rec.t_s.size:
        return rec
    cut = {f: getattr(rec, f)[:n] for f in ("t_s", "pw_q_us", "pw_h_us", "knee_angle_deg")}
    if getattr(rec, "current_ma", None):
        cut["current_ma"] = {m: v[:n] for m, v in rec.current_ma.items()}
    metadata = {**rec.metadata, "analysed_s": f"[{rec.t_s[0]:g}, {rec.t_s[n - 1]:g}]"}
    return replace(rec, metadata=metadata, **cut)


def _start_values(base: LegParams, recs: list[Protocol], start: dict[str, float] | None) -> dict[str, float]:
    """Template values, the sensor zero read off the samples before the first pulse, then ``start``."""
    values = template_values(base)
    values["sensor_offset_deg"] = rest_offset_deg(recs, math.degrees(base.theta0_rad))
    table = parameters_for(base)
    for name, v in (start or {}).items():
        if name not in table:
            raise IdentifyError(f"unknown parameter {name!r} in start (allowed: {', '.join(table)})")
        values[name] = float(v)
    return values


def _coarse_start(base, values, fixed, recs, reference_ma) -> dict[str, float]:
    """Each stimulated muscle's threshold and force scale (its model's ``threshold_key`` and ``force_key``) from a
    coarse grid, one muscle after the other: a leg far from the template must not leave the fit in another valley."""
    values = dict(values)
    model = muscle_model_of(base)
    for m in MUSCLES:
        threshold, force = f"{m}.{model.threshold_key}", f"{m}.{model.force_key}"
        if threshold in fixed:
            continue
        best, best_cost = None, math.inf
        for level in model.threshold_grid:
            for factor in FORCE_GRID:
                trial = {**values, threshold: level, force: values[force] * factor}
                cost = float(np.sum(_Problem(base, trial, [], recs, reference_ma, None).residual(np.empty(0)) ** 2))
                if cost < best_cost:
                    best, best_cost = trial, cost
        values = best
    return values


@dataclass
class _Fit:
    values: dict[str, float]
    ci: dict[str, tuple[float, float]]
    corr: np.ndarray
    tau: float
    free: list[str]
    sol: object
    nfev: int = 0
    history: list[dict] = field(default_factory=list)  # per round: free parameters, NRMSD, what was held after it


def _fit(base, values, fixed, recs, reference_ma, progress, max_rounds) -> _Fit:
    """Least squares, then hold the worst-pinned parameter at the template's value and refit, until
    every free interval is narrower than its value (or ``max_rounds``)."""
    template = template_values(base)
    history, nfev = [], 0
    for rounds in range(1, max_rounds + 1):
        free = [n for n in parameters_for(base) if n not in fixed]
        prob = _Problem(base, values, free, recs, reference_ma, progress)
        if progress:
            progress(f"round {rounds}: {len(free)} free parameters")
        sol = _fit_round(prob, values)
        nfev += prob.nfev
        values = prob.values(sol.x)
        ci, corr, tau = _intervals(prob, sol)
        history.append({"free": len(free), "nrmsd_pct": 100.0 * math.sqrt(2.0 * sol.cost / len(recs)), "held": ""})
        if progress:
            progress(f"round {rounds}: NRMSD {history[-1]['nrmsd_pct']:.2f} % after {prob.nfev} simulations")
        bad = _unpinned(ci, values, template, fixed, corr, free)
        if bad is None or rounds == max_rounds:
            return _Fit(values, ci, corr, tau, free, sol, nfev, history)
        fixed[bad[0]] = bad[1]
        history[-1]["held"] = bad[0]
        values[bad[0]] = template[bad[0]]
        if progress:
            progress(f"holding {bad[0]}: {bad[1]}")
    raise AssertionError("unreachable")


def _warnings(history: list[dict]) -> list[str]:
    """Where holding a value at the template's cost more than a tenth of the fit: the template binds."""
    first, last = history[0]["nrmsd_pct"], history[-1]["nrmsd_pct"]
    if last <= 1.1 * first:
        return []
    held = ", ".join(h["held"] for h in history if h["held"])
    return [f"holding {held} at the template's values raised the NRMSD from {first:.2f} % to {last:.2f} %: the "
            "template's values bind (a template whose held values suit this leg better may fit better)"]


def identify(recordings, template: str | Path | LegParams = "S6L", *, name: str | None = None,
             start: dict[str, float] | None = None, max_rounds: int = 8, progress=None,
             muscle_model: str | None = None) -> IdentifyResult:
    """Fit a leg to recordings (SPEC 5 files or ``Protocol`` objects with the measured angle).

    template: the leg the fit starts from and whose unpinned values it keeps (name, .toml or LegParams).
    start: values to start from instead of the template's (names of ``parameters_for`` the leg).
    muscle_model: the muscles' model to fit (``fes_gym.model.muscles.MUSCLE_MODELS``; None: the template's own;
    a template of another model starts from that model's plausible values for its forces).
    progress: a callable taking one line of text (None: silent). Returns an ``IdentifyResult``.
    Recordings none of which delivers a pulse (a pendulum test) identify the joint alone (``fes_gym.pendulum``).
    """
    recs = [_first_part(as_recording(r), progress) for r in recordings]
    if recs and not any(stimulates(r, m) for r in recs for m in MUSCLES):  # a pendulum test: the joint alone
        from fes_gym.pendulum import identify_joint  # imported here: it builds on this module

        return identify_joint(recs, load_subject(template), name=name,
                              template=template.name if isinstance(template, LegParams) else str(template))
    freq = _check_recordings(recs)
    base = load_subject(template)
    if muscle_model is not None:
        base = with_muscle_model(base, muscle_model)
    table = parameters_for(base)
    if math.isfinite(freq):
        base = replace(base, frequency_hz=freq)
    pw_top = max(max(r.pw_q_us.max(), r.pw_h_us.max()) for r in recs)
    base = replace(base, pw_scale_us=max(base.pw_scale_us, float(pw_top)))  # Eq. 3's scale covers the recordings
    reference_ma = reference_currents(recs)
    fixed = _initial_fixed(recs, muscle_model_of(base))
    values = _start_values(base, recs, start)
    swings = free_swings(recs)
    joint = _joint_from_swings(base, swings) if start is None else None
    if joint is not None:  # the recordings' own free swings show the joint: held there while the muscles are fitted
        values.update(joint[0])
        fixed.update({n: joint[1] for n in joint[0]})
    if start is None:
        values = _coarse_start(base, values, fixed, recs, reference_ma)
    fit = _fit(base, values, fixed, recs, reference_ma, progress, max_rounds)
    values, free, corr = fit.values, fit.free, fit.corr
    models = [model_angle(base, values, r, reference_ma) for r in recs]
    names = recording_names(recs)
    masks = [measured_samples(r) for r in recs]
    per = {n: nrmsd(mdl[k], r.knee_angle_deg[k]) for n, mdl, r, k in zip(names, models, recs, masks)}
    correlations = [(free[i], free[j], float(corr[i, j])) for i in range(len(free)) for j in range(i + 1, len(free))
                    if abs(corr[i, j]) > CORRELATION_REPORTED]
    leg = replace(leg_with(base, values, reference_ma), name=name or base.name, source="",
                  notes=leg_notes(base, values, fixed, reference_ma, names))
    ci95, fixed = _bounds_reached(values, fit.ci, fixed, table)
    return measured_at_rest(IdentifyResult(
        leg=leg, values=values, ci95=ci95, fixed=fixed, units={n: table[n][0] for n in table},
        correlations=sorted(correlations, key=lambda c: -abs(c[2])),
        nrmsd_pct=float(math.sqrt(np.mean(np.square(list(per.values()))))), per_recording_nrmsd_pct=per,
        noise_floor_deg=float(np.median([noise_floor_deg(r.knee_angle_deg[k]) for r, k in zip(recs, masks)])),
        rest_rms_deg=rest_rms_deg(recs),
        sensor_offset_deg=values["sensor_offset_deg"], reference_current_ma=reference_ma, model_deg=models,
        recordings=[r.path for r in recs], template=template.name if isinstance(template, LegParams) else str(template),
        autocorrelation_factor=fit.tau, rounds=fit.history, warnings=_warnings(fit.history), nfev=fit.nfev,
        success=bool(fit.sol.success), message=str(fit.sol.message),
        extra={"analysed_s": {n: r.metadata["analysed_s"] for n, r in zip(names, recs) if "analysed_s" in r.metadata}},
    ), recs, swings)


def _bounds_reached(values: dict, ci95: dict, fixed: dict, table: dict) -> tuple[dict, dict]:
    """The intervals and held parameters with every fitted value at a bound moved from the first to the second:
    the fit stopped there, so the recordings did not pin it (the leg keeps the value the prediction used)."""
    ci95, fixed = dict(ci95), dict(fixed)
    for name in list(ci95):
        bounds = at_bound(name, values[name], table)
        if bounds is not None:
            del ci95[name]
            fixed[name] = (f"at its bound: the fit ended at {values[name]:.4g} {table[name][0]}, a bound of the "
                           f"range [{bounds[0]:g}, {bounds[1]:g}] it allows, so the recordings do not identify it "
                           "(the model's form cannot hold them inside it); the leg keeps that value")
    return ci95, fixed


def measured_at_rest(res: IdentifyResult, recs: list[Protocol], swings: list[list]) -> IdentifyResult:
    """The result with its noise floor measured on the recordings' rests (``fes_gym.noise``; the second-difference
    value kept in ``identify.json`` as ``noise_floor_white_deg``, and used where no recording rests) and every free
    swing of the recordings (``free_swings``), measured and as the identified leg swings it (SPEC 7)."""

    rest = measure_rest_noise(recs, swings=swings)
    res.extra["noise"] = {"noise_floor_white_deg": res.noise_floor_deg, "rest_noise": rest.to_json() if rest else None}
    if rest is not None:
        res.noise_floor_deg = rest.rms_deg
    res.extra["free_swings"] = [s.to_json() for each in swings for s in add_model(each, res.leg)]
    res.extra["free_swings_amplitude_trend"] = amplitude_trend(res.extra["free_swings"])
    return res
