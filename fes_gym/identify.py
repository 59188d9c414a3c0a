"""Identify a leg from recordings: least squares on the fast simulator, with 95 % intervals (SPEC 7).

Command line::

    python -m fes_gym.identify REC.csv [REC.csv ...] --template S6L --out LEG.toml [--report DIR]

What is fitted, each value starting from the template leg (``PARAMETERS`` lists names, units, bounds):

- the joint: gravity torque K, viscosity B, and the angle sensor's zero (a measurement effect, reported
  apart); the inertia J is held: the angle alone shows only the ratios of torques to J (SPEC 7). Where the
  recordings hold free swings of 5 deg or more (releases after a burst, falls), K and B are the ones those
  swings show (``fes_gym.swings.joint_from_swings``) and are held there while the muscles are fitted: fitted
  on the whole recordings, B traded with the muscles' relaxation (a real knee: damping ratio 0.14 against its
  swings' 0.084);
- per stimulated muscle: force scale Fcm (Kcm follows it, SPEC 3), recruitment slope c2 and inflexion
  c3 (Eq. 3), calcium rates Uc, Ur (Eq. 4), an electromechanical delay, and how the stimulation
  current moves the recruitment curve.

The current acts through the charge per pulse: a pulse at current I recruits like a pulse of
``PW (I / I_ref)^gamma`` at the reference current ``I_ref`` (that of the first recording stimulating the
muscle; recording metadata ``current_quadriceps_ma``, ``current_hamstrings_ma``), which moves the
curve of Eq. 3 exactly as ``c2 -> c2 (I / I_ref)^gamma, c3 -> c3 (I_ref / I)^gamma``. ``gamma = 1``
(charge, a plausible value) is held unless the recordings hold two currents for that muscle.

The delay is the leg's (``MuscleParams.delay_s``), simulated as ``fes_gym.simulator.delayed_commands`` says:
the shared delay shifts the simulated angle in time (smooth in the delay), and with two muscles, the later
muscle's PW command by the difference.
The fit starts from a coarse grid of each muscle's threshold and force, then least squares. A parameter
whose 95 % interval is wider than its value is held at the template's value and the fit redone (a warning
says when that costs more than a tenth of the NRMSD); intervals come from the Jacobian at the optimum,
the residual variance inflated by the residual's integrated autocorrelation time (samples of a
recording are not independent). Samples inside a recording's ``angle_gaps_s`` are not fitted.
Everything fitted is in the leg file (SPEC 3: delays, sensor zero, reference currents and exponents), so
``fes_gym.simulator.simulate`` of the leg reproduces ``model_angle``. A fitted value that ends at a bound
of ``PARAMETERS`` is reported as not identified ("at its bound"), though the leg keeps it (the fit used it).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from fes_gym.cli.common import ArgumentParser, Outputs, UsageError, run, write_text_atomic
from fes_gym.criteria import nrmsd
from fes_gym.errors import InputError
from fes_gym.io import (
    Protocol,
    json_text,
    measured_samples,
    metadata_frequency_hz,
    read_protocol,
    recording_currents,
)
from fes_gym.model import LegParams
from fes_gym.model.muscles import HUXLEY, MUSCLE_MODELS, MuscleModel, muscle_model_of, with_muscle_model
from fes_gym.noise import measure_rest_noise, noise_floor_deg
from fes_gym.plotting import save_figure
from fes_gym.simulator import simulate
from fes_gym.subjects import SUBJECTS, SubjectError, check_leg_name, leg_from_text, leg_text, load_subject
from fes_gym.swings import add_model, find_free_swings, joint_from_swings

MUSCLES = ("quadriceps", "hamstrings")
MIN_SWING_DEG = 5.0  # a free swing this large shows the joint (smaller ones swing stiffer: 1.2-1.6 Hz on one real
# knee where its large ones swing at 0.96 Hz), and at least MIN_SWINGS of them identify it (plausible values)
MIN_SWINGS = 2

# name -> (unit, lower bound, upper bound); muscle names are prefixed "quadriceps." / "hamstrings."
JOINT_PARAMETERS = {
    "inertia_kgm2": ("kg m^2", 1e-3, 5.0),
    "static_torque_nm": ("N m", 0.05, 100.0),
    "viscosity_nms": ("N m s/rad", 0.0, 20.0),
    "sensor_offset_deg": ("deg", -30.0, 30.0),
}
# what every muscle model's muscle has besides its own (``MuscleModel.fitted``): the leg's (SPEC 3)
SHARED_MUSCLE_PARAMETERS = {
    "delay_s": ("s", 0.0, 0.25),
    "current_exponent": ("1", 0.0, 5.0),
}


def muscle_parameters(model: MuscleModel) -> dict[str, tuple[str, float, float]]:
    """A muscle's fitted parameters under a muscle model: name -> (unit, lower bound, upper bound)."""
    return {**model.fitted, **SHARED_MUSCLE_PARAMETERS}


def _parameter_table(model: MuscleModel) -> dict[str, tuple[str, float, float]]:
    return {**JOINT_PARAMETERS, **{f"{m}.{k}": v for m in MUSCLES for k, v in muscle_parameters(model).items()}}


MUSCLE_PARAMETERS = muscle_parameters(HUXLEY)
PARAMETERS = _parameter_table(HUXLEY)  # the paper's muscle (SPEC 2)


def parameters_for(leg: LegParams) -> dict[str, tuple[str, float, float]]:
    """What identification fits on a leg: ``PARAMETERS`` for the paper's muscle, else its muscle model's table."""
    model = muscle_model_of(leg)
    return PARAMETERS if model is HUXLEY else _parameter_table(model)
# parameters that may be 0, fitted as (value + c) / c: name -> c
ADDITIVE = {"sensor_offset_deg": 1.0, "quadriceps.delay_s": 0.02, "hamstrings.delay_s": 0.02}
CHARGE_EXPONENT = 1.0  # recruitment follows the charge per pulse (plausible value)
WHY_INERTIA = "the angle alone shows only the ratios of torques to inertia: J held at the template's value"
CORRELATION_REPORTED = 0.8
FORCE_GRID = (0.5, 1.0, 2.0)  # coarse start: factor on the template's force scale (``MuscleModel.force_key``)
FD_STEP = 1e-3  # forward-difference step in scaled parameters (all of order 1; the model is not smooth below)
# a fitted value this close to a bound (a fraction of the bound, or of an additive parameter's scale) is at it
BOUND_TOLERANCE = 1e-3


class IdentifyError(ValueError):
    """Recordings or a template that cannot be identified from; the message is one line."""


@dataclass
class IdentifyResult:
    """What ``identify`` found, in the style of ``scipy.optimize.OptimizeResult``.

    leg: the identified leg at the reference currents (``reference_current_ma``), loadable everywhere.
    values: every parameter of ``PARAMETERS`` (unit in ``units``), free or held.
    ci95: name -> (lo, hi), the 95 % interval of each free parameter (held ones: absent).
    fixed: name -> why, for every parameter held (the inertia, unstimulated muscles, unpinned values).
    correlations: (a, b, r) for the free parameters whose estimates correlate above |0.8|.
    nrmsd_pct: Eq. 19 over all recordings (root mean square of the per-recording values, each over its measured range);
    per_recording_nrmsd_pct: name -> Eq. 19 of each recording, over its measured samples (``measured_samples``).
    noise_floor_deg: the sensor noise measured on the recordings' rests, its colour included (``measured_at_rest``;
        the second-difference white-noise estimate, ``noise_floor_white_deg``, where no recording rests).
    rest_rms_deg: RMS of the angle about its median before the first pulse (the sensor's slow wander at rest
        included, which a white-noise estimate misses; None when no recording rests 0.5 s first).
    sensor_offset_deg: measured = model + offset (the sensor's zero; a measurement effect, not physics).
    reference_current_ma: muscle -> current the leg's recruitment curve refers to (None: not recorded).
    model_deg: per recording, the identified model's angle as the sensor would read it (offset added).
    autocorrelation_factor: the residual's integrated autocorrelation time (samples), by which variances were inflated.
    rounds: per fit run (one more each time a parameter had to be held): free parameters, NRMSD, the one held after.
    warnings: sentences for the user (a held value that binds the fit); nfev: simulations in all.
    """

    leg: LegParams
    values: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    fixed: dict[str, str]
    units: dict[str, str]
    correlations: list[tuple[str, str, float]]
    nrmsd_pct: float
    per_recording_nrmsd_pct: dict[str, float]
    noise_floor_deg: float
    rest_rms_deg: float | None
    sensor_offset_deg: float
    reference_current_ma: dict[str, float | None]
    model_deg: list[np.ndarray]
    recordings: list[str]
    template: str
    autocorrelation_factor: float = 1.0
    rounds: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    nfev: int = 0
    success: bool = True
    message: str = ""
    extra: dict = field(default_factory=dict)

    def simulate(self, recording: Protocol | str | Path) -> np.ndarray:
        """The identified model's angle (deg, as the sensor reads it) for any recording: its currents move
        the recruitment curves, the delays and the sensor offset apply (``model_deg`` holds it for the fitted ones)."""
        return model_angle(self.leg, self.values, _as_recording(recording), self.reference_current_ma)

    def leg_for(self, recording: Protocol | str | Path) -> LegParams:
        """The identified leg at a recording's currents (one per muscle; a current that changes within the
        recording is ``simulate``'s ``currents_ma`` per sample)."""
        return self.leg.at_currents(recording_currents(_as_recording(recording)))

    def to_json(self) -> dict:
        """The SPEC 7 ``identify.json`` content."""
        params = {}
        for name, value in self.values.items():
            ci = self.ci95.get(name)
            params[name] = {"value": value, "unit": self.units[name], "ci95": list(ci) if ci else None,
                            "fixed": name in self.fixed, "why": self.fixed.get(name, "")}
        return {
            "recordings": self.recordings,
            "template": self.template,
            "muscle_model": muscle_model_of(self.leg).name,
            "parameters": params,
            "correlations": [[a, b, round(r, 3)] for a, b, r in self.correlations],
            "fit": {"nrmsd_pct": self.nrmsd_pct, "per_recording": self.per_recording_nrmsd_pct,
                    "noise_floor_deg": self.noise_floor_deg, "rest_rms_deg": self.rest_rms_deg,
                    **self.extra.get("noise", {})},
            "measurement": {"sensor_offset_deg": self.sensor_offset_deg},
            "reference_current_ma": self.reference_current_ma,
            "pw_scale_us": self.leg.pw_scale_us,
            "autocorrelation_factor": self.autocorrelation_factor,
            "rounds": self.rounds,
            "warnings": self.warnings,
            "nfev": self.nfev,
            "free_swings": self.extra.get("free_swings", []),
            # recordings longer than the diagnosis reads whole, fitted on their first part (s from the start)
            "analysed_s": self.extra.get("analysed_s", {}),
        }


def rest_rms_deg(recs: list[Protocol], min_rest_s: float = 0.5) -> float | None:
    """RMS of the angle about its median over the samples before the first pulse, pooled over the recordings
    that rest at least min_rest_s first (None: none does)."""
    sq, n = 0.0, 0
    for r in recs:
        first = int(np.flatnonzero((r.pw_q_us > 0) | (r.pw_h_us > 0))[0])
        if r.t_s[first] - r.t_s[0] >= min_rest_s:
            a = r.knee_angle_deg[:first][measured_samples(r)[:first]]
            sq, n = sq + float(np.sum((a - np.median(a)) ** 2)), n + a.size
    return math.sqrt(sq / n) if n else None


def stimulates(rec: Protocol, muscle: str) -> bool:
    """Whether the recording delivers any pulse to the muscle."""
    return bool(((rec.pw_q_us if muscle == "quadriceps" else rec.pw_h_us) > 0).any())


def leg_with(template: LegParams, values: dict[str, float], reference_ma: dict[str, float | None] | None = None
             ) -> LegParams:
    """The template leg with the values of ``values`` (unknown names are ignored) and, where given, the
    currents its recruitment curves refer to: everything a fit finds, as the leg (SPEC 3)."""
    model = muscle_model_of(template)
    muscles = {}
    for m in MUSCLES:
        changes = {k: values[f"{m}.{k}"] for k in SHARED_MUSCLE_PARAMETERS if f"{m}.{k}" in values}
        if reference_ma is not None:
            changes["current_ma"] = reference_ma.get(m)
        muscles[m] = replace(getattr(template, m), **changes)
    joint = {k: values[k] for k in ("inertia_kgm2", "static_torque_nm", "viscosity_nms", "sensor_offset_deg")
             if k in values}
    leg = replace(template, **joint, **muscles)
    for m in MUSCLES:
        own = {k: values[f"{m}.{k}"] for k in model.fitted if f"{m}.{k}" in values}
        if own:
            leg = model.with_muscle_values(leg, m, own)
    fcm_q = leg.quadriceps.fcm_n
    return replace(leg, fcm_first_n=fcm_q, fcm_updated_n=fcm_q, fcm="first")


def recording_current_ma(rec: Protocol) -> dict[str, float | np.ndarray | None]:
    """Per muscle, the current of a recording as ``simulate`` takes it: one per sample where the recording
    carries one that changes (``current_ma``, e.g. an EMA log), else ``recording_currents``'."""
    per_sample = getattr(rec, "current_ma", None) or {}
    return {m: per_sample.get(m) if c is None and per_sample.get(m) is not None else c
            for m, c in recording_currents(rec).items()}


def model_angle(template: LegParams, values: dict[str, float], rec: Protocol,
                reference_ma: dict[str, float | None]) -> np.ndarray:
    """The identified model's angle for one recording, as its sensor reads it: ``simulate`` of the leg the
    values make (``leg_with``: delays, sensor zero and currents are the leg's, SPEC 3)."""
    leg = leg_with(template, values, reference_ma)
    return simulate(leg, rec.t_s, rec.pw_q_us, rec.pw_h_us, recorded_pw=True,
                    currents_ma=recording_current_ma(rec)).theta_deg


def template_values(template: LegParams) -> dict[str, float]:
    """Every parameter of ``PARAMETERS`` at the template's value (a seed leg: no delay, no offset, charge exponent)."""
    values = {"inertia_kgm2": template.inertia_kgm2, "static_torque_nm": template.static_torque_nm,
              "viscosity_nms": template.viscosity_nms, "sensor_offset_deg": template.sensor_offset_deg}
    model = muscle_model_of(template)
    for m in MUSCLES:
        mus = getattr(template, m)
        values.update({f"{m}.{k}": v for k, v in model.muscle_values(template, m).items()})
        values.update({f"{m}.{k}": getattr(mus, k) for k in SHARED_MUSCLE_PARAMETERS})
    return values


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


def _as_recording(item: Protocol | str | Path) -> Protocol:
    return item if isinstance(item, Protocol) else read_protocol(item, recording=True)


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


def reference_currents(recs: list[Protocol]) -> dict[str, float | None]:
    """Per muscle, the current of the first recording that stimulates it (None: none recorded)."""
    currents = [recording_currents(r) for r in recs]
    return {m: next((c[m] for c, r in zip(currents, recs) if c[m] is not None and stimulates(r, m)), None)
            for m in MUSCLES}


def rest_offset_deg(recs: list[Protocol], theta0_deg: float) -> float:
    """The sensor zero as the samples before the first pulse read it (median over recordings; 0 if none)."""
    rest = []
    for r in recs:
        first = np.flatnonzero((r.pw_q_us > 0) | (r.pw_h_us > 0))[0]
        if first > 0:
            rest.append(float(np.median(r.knee_angle_deg[:first])) - theta0_deg)
    return float(np.median(rest)) if rest else 0.0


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
    recs = [_first_part(_as_recording(r), progress) for r in recordings]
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
                  notes=_leg_notes(base, values, fixed, reference_ma, names))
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


def at_bound(name: str, value: float, table: dict | None = None) -> tuple[float, float] | None:
    """The range the fit allows a parameter (``table``, default ``PARAMETERS``) when its value ends at one of its
    bounds (within BOUND_TOLERANCE of the bound, or of an additive parameter's scale), else None."""
    _, lo, hi = (PARAMETERS if table is None else table)[name]
    return (lo, hi) if any(abs(value - b) <= BOUND_TOLERANCE * max(abs(b), ADDITIVE.get(name, 0.0)) for b in (lo, hi)
                           ) else None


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


def recording_names(recs: list[Protocol]) -> list[str]:
    """A short, unique name per recording: the file name, else its path, else its position."""
    names = [Path(r.path).name if r.path else f"recording {k + 1}" for k, r in enumerate(recs)]
    if len(set(names)) < len(names):
        names = [r.path or f"recording {k + 1}" for k, r in enumerate(recs)]
    return names if len(set(names)) == len(names) else [f"{k + 1}: {n}" for k, n in enumerate(names)]


def _leg_notes(base: LegParams, values: dict, fixed: dict, reference_ma: dict, names: list[str]) -> str:
    parts = [f"identified by fes_gym.identify from {', '.join(names)} (template {base.name})"]
    for m in MUSCLES:
        if f"{m}.delay_s" not in fixed:
            parts.append(f"{m} electromechanical delay {1e3 * values[m + '.delay_s']:.0f} ms")
        if reference_ma[m]:
            parts.append(f"{m} recruitment at {reference_ma[m]:g} mA")
    parts.append(f"sensor zero offset {values['sensor_offset_deg']:+.2f} deg (a measurement effect, in "
                 "sensor_offset_deg)")
    return "; ".join(parts)


def leg_toml(leg: LegParams) -> str:
    """A SPEC 3 leg file holding every value of ``leg`` explicitly (``subjects.leg_text``; PW_min the one the loader
    derives from the fitted curve); IdentifyError where the loader would refuse it (e.g. a half point so high that
    PW_min passes PW_max)."""
    text = leg_text(replace(leg, pw_min_us=None), comments=[
        f"Leg {leg.name}, every value explicit. What was fitted, with its interval: identify.json.",
        "Values not fitted are the template's (SPEC 3 plausible values unless the template says otherwise)."])
    try:  # what identify writes it can load: a leg the loader refuses is never written
        leg_from_text(text, f"identified leg {leg.name}")
    except SubjectError as exc:
        raise IdentifyError(f"{exc}: the fit leaves no leg file the tools can load, so none is written") from None
    return text


def write_leg_toml(result: IdentifyResult | LegParams, path: str | Path) -> Path:
    """Write the identified leg as a SPEC 3 file, atomically; ``load_subject(path)`` reads it back."""
    leg = result.leg if isinstance(result, IdentifyResult) else result
    return write_text_atomic(Path(path), leg_toml(leg))


def identify_json(result: IdentifyResult) -> str:
    return json_text(result.to_json(), indent=2)


def write_identify_json(result: IdentifyResult, path: str | Path) -> Path:
    """Write SPEC 7's ``identify.json``, atomically."""
    return write_text_atomic(path, identify_json(result))


def figure_png(result: IdentifyResult, index: int, rec: Protocol) -> bytes:
    """Measured vs identified angle of one recording, the residual below, as PNG bytes."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = result.model_deg[index]
    name = list(result.per_recording_nrmsd_pct)[index]
    fig, (ax, ax_res, ax_pw) = plt.subplots(3, 1, figsize=(10, 7), sharex=True,
                                            gridspec_kw={"height_ratios": [3, 1.2, 1.2]})
    ax.plot(rec.t_s, rec.knee_angle_deg, color="k", lw=1.0, label="measured")
    ax.plot(rec.t_s, model, color="C0", lw=1.0, label="identified model")
    ax.set_ylabel("knee angle (deg)\n0 = full extension")
    ax.invert_yaxis()
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{name}: NRMSD {result.per_recording_nrmsd_pct[name]:.2f} % (Eq. 19, over the measured range)")
    ax_res.plot(rec.t_s, rec.knee_angle_deg - model, color="C3", lw=0.8)
    ax_res.axhline(0.0, color="0.6", lw=0.5)
    ax_res.set_ylabel("measured -\nmodel (deg)")
    ax_pw.plot(rec.t_s, rec.pw_q_us, color="C1", lw=0.8, label="quadriceps")
    ax_pw.plot(rec.t_s, rec.pw_h_us, color="C2", lw=0.8, label="hamstrings")
    ax_pw.set_ylabel("PW (us,\nas recorded)")
    ax_pw.set_xlabel("time (s)")
    ax_pw.legend(loc="best", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    save_figure(fig, buf, dpi=100)
    plt.close(fig)
    return buf.getvalue()


def main(argv=None) -> int:
    parser = ArgumentParser(prog="python -m fes_gym.identify",
                            description="Fit a leg to recordings (SPEC 5 CSV with knee_angle_deg) by least squares "
                                        "on the fast simulator; write the leg file and identify.json (SPEC 7).")
    parser.add_argument("recordings", nargs="+", help="SPEC 5 recordings (PW up to 1000 us taken as recorded)")
    parser.add_argument("--template", default="S6L", help=f"leg to start from ({', '.join(SUBJECTS)} or a .toml file)")
    parser.add_argument("--out", required=True, help="leg file to write (.toml)")
    parser.add_argument("--name", help="the identified leg's name (default: the --out file's stem)")
    parser.add_argument("--muscle-model", choices=tuple(MUSCLE_MODELS),
                        help="the muscles' model to fit (default: the template's own)")
    parser.add_argument("--report", help="folder for identify.json and a figure per recording (default: "
                                         "identify.json beside --out)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.suffix != ".toml":
        raise UsageError(f"--out {args.out!r}: a leg file must end in .toml")
    check_leg_name("--name" if args.name else f"--out {out} (the leg's name)", args.name or out.stem)
    report = Path(args.report) if args.report else None
    recs = [_as_recording(p) for p in args.recordings]
    load_subject(args.template)  # a bad template fails before the fit
    inputs = [*args.recordings, args.template if args.template.endswith(".toml") else None]
    with Outputs(inputs) as outputs:
        leg_tmp = outputs.file(out, "--out")
        json_path = (outputs.folder(report, "--report") if report else out.parent) / "identify.json"
        json_tmp = outputs.file(json_path, "--report" if report else "--out (identify.json beside it)")
        figure_tmps = [outputs.file(report / f"fit_{k + 1}_{Path(r.path).stem}.png", "--report")
                       for k, r in enumerate(recs)] if report else []
        res = identify(recs, args.template, name=args.name or out.stem, muscle_model=args.muscle_model,
                       progress=lambda line: print(f"identify: {line}", file=sys.stderr, flush=True))
        leg_tmp.write_text(leg_toml(res.leg), encoding="utf-8")
        json_tmp.write_text(identify_json(res), encoding="utf-8")
        for k, (tmp, r) in enumerate(zip(figure_tmps, recs)):
            tmp.write_bytes(figure_png(res, k, r))
    for line in res.warnings:
        print(f"identify: warning: {line}", file=sys.stderr)
    print(f"{out}: leg {res.leg.name}, NRMSD {res.nrmsd_pct:.2f} % over {len(recs)} recording(s) "
          f"({', '.join(f'{k} {v:.2f} %' for k, v in res.per_recording_nrmsd_pct.items())}); "
          f"{len(res.ci95)} parameters fitted, {len(res.fixed)} held; {json_path}")
    return 0


def measured_at_rest(res: IdentifyResult, recs: list[Protocol], swings: list[list]) -> IdentifyResult:
    """The result with its noise floor measured on the recordings' rests (``fes_gym.noise``; the second-difference
    value kept in ``identify.json`` as ``noise_floor_white_deg``, and used where no recording rests) and every free
    swing of the recordings (``free_swings``), measured and as the identified leg swings it (SPEC 7)."""

    rest = measure_rest_noise(recs, swings=swings)
    res.extra["noise"] = {"noise_floor_white_deg": res.noise_floor_deg, "rest_noise": rest.to_json() if rest else None}
    if rest is not None:
        res.noise_floor_deg = rest.rms_deg
    res.extra["free_swings"] = [s.to_json() for each in swings for s in add_model(each, res.leg)]
    return res


if __name__ == "__main__":
    sys.exit(run(main, prog="python -m fes_gym.identify"))
