"""A classical Hammerstein model of the stimulated knee, identified on the same recordings as the leg.

Per muscle, a static recruitment sigmoid of the PW (Eq. 3's form, no calcium or contraction dynamics)
feeds a first-order activation (time constant tau, a delay before it); the two activations drive a
second-order pendulum with gravity, divided through by the inertia (only the ratios show in the angle):

    a_m' = (sigmoid_m(PW_m(t - d_m)) - a_m) / tau_m,   sigmoid_m(PW) = 1 / (1 + exp(c2_m (c3_m - PW / scale)))
    theta_r'' = g_q a_q - g_h a_h - b theta_r' - w2 sin(theta_r),   theta_r = theta0 - theta

with the sensor reading theta + offset. A pulse width of 0 (nothing delivered) gives sigmoid 0. The
stimulation current moves the curve by the charge per pulse, as in ``fes_gym.identify``. It is the
comparison model of the session report: a black box of the same inputs, fitted by least squares.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit
from scipy.optimize import least_squares

from fes_gym.criteria import nrmsd
from fes_gym.identify import (
    CHARGE_EXPONENT,
    MUSCLES,
    recording_current_ma,
    recording_names,
    reference_currents,
    rest_offset_deg,
    stimulates,
)
from fes_gym.identify.fit import _check_recordings
from fes_gym.identify.legs import as_recording
from fes_gym.io import Protocol, measured_samples

SUBSTEPS = 4  # RK4 steps per sample (2.5 ms at 100 Hz: the pendulum's period is ~1 s)
# name -> (unit, start, lower, upper); muscle names are prefixed "quadriceps." / "hamstrings."
JOINT = {
    "w2_per_s2": ("1/s^2 (K/J)", 30.0, 1.0, 500.0),
    "b_per_s": ("1/s (B/J)", 2.0, 0.0, 100.0),
    "sensor_offset_deg": ("deg", 0.0, -30.0, 30.0),
}
MUSCLE = {
    "gain_per_s2": ("1/s^2 (torque at full recruitment / J)", 40.0, 0.1, 2000.0),
    "c2": ("1", 8.0, 0.5, 80.0),
    "c3": ("fraction of pw_scale_us", 0.5, 0.01, 2.0),
    "tau_s": ("s", 0.15, 0.01, 2.0),
    "delay_s": ("s", 0.03, 0.0, 0.25),
}


@dataclass
class HammersteinResult:
    """A fitted Hammerstein model, in the style of ``scipy.optimize.OptimizeResult``.

    params: name -> value (units in ``units``); muscles never stimulated keep their start values.
    pw_scale_us: the PW normalisation of the sigmoids; theta0_deg: the rest angle (gravity's zero).
    reference_current_ma: muscle -> current the sigmoid refers to (None: not recorded).
    nrmsd_pct: Eq. 19 over the recordings (root mean square of per_recording_nrmsd_pct);
    model_deg: per recording, the fitted model's angle as the sensor reads it.
    """

    params: dict[str, float]
    units: dict[str, str]
    pw_scale_us: float
    theta0_deg: float
    reference_current_ma: dict[str, float | None]
    nrmsd_pct: float
    per_recording_nrmsd_pct: dict[str, float]
    model_deg: list[np.ndarray]
    nfev: int = 0
    success: bool = True
    message: str = ""
    extra: dict = field(default_factory=dict)

    def predict(self, recording: Protocol | str | Path, quadriceps_gain_factor: float = 1.0,
                quadriceps_delay_s: float | None = None) -> np.ndarray:
        """The model's angle (deg, as the sensor reads it) for any recording or protocol with PW columns, at
        its currents (one per sample where it changes), the quadriceps gain scaled by ``quadriceps_gain_factor``
        and its delay ``quadriceps_delay_s`` (None: the fitted one): what an update of the model moves, as a
        capacity factor and a delay move the leg's."""
        rec = as_recording(recording)
        gain = "quadriceps.gain_per_s2"
        params = {**self.params, gain: self.params[gain] * quadriceps_gain_factor}
        if quadriceps_delay_s is not None:
            params["quadriceps.delay_s"] = quadriceps_delay_s
        return simulate_hammerstein(params, rec.t_s, rec.pw_q_us, rec.pw_h_us, pw_scale_us=self.pw_scale_us,
                                    theta0_deg=self.theta0_deg, currents_ma=recording_current_ma(rec),
                                    reference_current_ma=self.reference_current_ma)

    def to_json(self) -> dict:
        return {"model": "hammerstein", "params": self.params, "units": self.units, "pw_scale_us": self.pw_scale_us,
                "theta0_deg": self.theta0_deg, "reference_current_ma": self.reference_current_ma,
                "fit": {"nrmsd_pct": self.nrmsd_pct, "per_recording": self.per_recording_nrmsd_pct}}


@njit(cache=True)
def _rk4(theta_r0, drive, dt, w2, b, gains, taus):
    """theta_r (rad) at each sample; drive (n, 2): each muscle's sigmoid, held over each sample interval."""
    n = drive.shape[0]
    out = np.empty(n)
    x = np.array([theta_r0, 0.0, 0.0, 0.0])
    h = dt / SUBSTEPS
    k = np.empty((4, 4))
    for i in range(n):
        out[i] = x[0]
        if i == n - 1:
            break
        for _ in range(SUBSTEPS):
            for s in range(4):
                c = 0.0 if s == 0 else (0.5 if s < 3 else 1.0)
                y = x + c * h * k[s - 1] if s > 0 else x.copy()
                k[s, 0] = y[1]
                k[s, 1] = gains[0] * y[2] - gains[1] * y[3] - b * y[1] - w2 * math.sin(y[0])
                k[s, 2] = (drive[i, 0] - y[2]) / taus[0]
                k[s, 3] = (drive[i, 1] - y[3]) / taus[1]
            x = x + h / 6.0 * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3])
    return out


def _sigmoid(pw_us: np.ndarray, c2: float, c3: float, scale_us: float) -> np.ndarray:
    z = np.clip(c2 * (c3 - pw_us / scale_us), -50.0, 50.0)
    return np.where(pw_us > 0.0, 1.0 / (1.0 + np.exp(z)), 0.0)


def simulate_hammerstein(params: dict[str, float], t_s, pw_q_us, pw_h_us=None, *, pw_scale_us: float,
                         theta0_deg: float = 90.0, currents_ma: dict | None = None,
                         reference_current_ma: dict | None = None) -> np.ndarray:
    """The Hammerstein model's knee angle (deg, offset added) on uniform samples t_s, from rest; ``currents_ma``:
    muscle -> one current (mA) or one per sample."""
    t = np.asarray(t_s, float)
    pws = {"quadriceps": np.asarray(pw_q_us, float),
           "hamstrings": np.zeros_like(t) if pw_h_us is None else np.asarray(pw_h_us, float)}
    drive = np.empty((t.size, 2))
    for j, m in enumerate(MUSCLES):
        cur, ref = (currents_ma or {}).get(m), (reference_current_ma or {}).get(m)
        # a current per sample (one that changes within the recording) scales each pulse, before its delay
        charge = (np.asarray(cur, float) / ref) ** CHARGE_EXPONENT if cur is not None and np.any(cur) and ref else 1.0
        pw = np.interp(t - params[f"{m}.delay_s"], t, pws[m] * charge, left=0.0)  # smooth in the delay
        drive[:, j] = _sigmoid(pw, params[f"{m}.c2"], params[f"{m}.c3"], pw_scale_us)
    gains = np.array([params[f"{m}.gain_per_s2"] for m in MUSCLES])
    taus = np.array([params[f"{m}.tau_s"] for m in MUSCLES])
    theta_r = _rk4(0.0, drive, (t[-1] - t[0]) / (t.size - 1), params["w2_per_s2"], params["b_per_s"], gains, taus)
    return theta0_deg - np.degrees(theta_r) + params["sensor_offset_deg"]


def _specs() -> dict[str, tuple]:
    return {**JOINT, **{f"{m}.{k}": v for m in MUSCLES for k, v in MUSCLE.items()}}


def identify(recordings, *, theta0_deg: float = 90.0, progress=None) -> HammersteinResult:
    """Fit the Hammerstein model to recordings (SPEC 5 files or ``Protocol`` objects with the angle)."""
    recs = [as_recording(r) for r in recordings]
    _check_recordings(recs)
    specs = _specs()
    params = {n: s[1] for n, s in specs.items()}
    free = [n for n in specs if "." not in n or any(stimulates(r, n.split(".")[0]) for r in recs)]
    scale_us = float(max(max(r.pw_q_us.max(), r.pw_h_us.max()) for r in recs))
    currents = [recording_current_ma(r) for r in recs]
    reference = reference_currents(recs)
    params["sensor_offset_deg"] = rest_offset_deg(recs, theta0_deg)
    for m, sign in (("quadriceps", 1.0), ("hamstrings", -1.0)):  # start where full recruitment holds the largest swing
        swings = [np.max(sign * (theta0_deg + params["sensor_offset_deg"] - r.knee_angle_deg)) for r in recs
                  if stimulates(r, m)]
        if swings:
            params[f"{m}.gain_per_s2"] = max(params["w2_per_s2"] * math.sin(math.radians(min(max(swings), 80.0))), 0.5)
    masks = [measured_samples(r) for r in recs]
    weights = [1.0 / (np.ptp(r.knee_angle_deg[k]) * math.sqrt(k.sum())) for r, k in zip(recs, masks)]
    shift = np.array([1.0 if n in ("sensor_offset_deg", "b_per_s") or n.endswith("delay_s") else 0.0 for n in free])

    def values(u):
        v = dict(params)
        v.update({n: float(x) for n, x in zip(free, u - shift)})
        return v

    def residual(u):
        v = values(u)
        parts = [w * (simulate_hammerstein(v, r.t_s, r.pw_q_us, r.pw_h_us, pw_scale_us=scale_us, theta0_deg=theta0_deg,
                                           currents_ma=c, reference_current_ma=reference) - r.knee_angle_deg)[k]
                 for w, r, c, k in zip(weights, recs, currents, masks)]
        res = np.concatenate(parts)
        return res if np.all(np.isfinite(res)) else np.full_like(res, 1e3)

    u0 = np.array([params[n] for n in free]) + shift
    lo = np.array([specs[n][2] for n in free]) + shift
    hi = np.array([specs[n][3] for n in free]) + shift
    sol = least_squares(residual, np.clip(u0, lo, hi), bounds=(lo, hi), x_scale=np.maximum(np.abs(u0), 0.05),
                        diff_step=1e-4, max_nfev=200)
    if progress:
        progress(f"hammerstein: {sol.nfev} evaluations, {sol.message}")
    fitted = values(sol.x)
    models = [simulate_hammerstein(fitted, r.t_s, r.pw_q_us, r.pw_h_us, pw_scale_us=scale_us, theta0_deg=theta0_deg,
                                   currents_ma=c, reference_current_ma=reference) for r, c in zip(recs, currents)]
    per = {n: nrmsd(mdl[k], r.knee_angle_deg[k]) for n, mdl, r, k in zip(recording_names(recs), models, recs, masks)}
    return HammersteinResult(
        params=fitted, units={n: s[0] for n, s in specs.items()}, pw_scale_us=scale_us, theta0_deg=theta0_deg,
        reference_current_ma=reference, nrmsd_pct=float(math.sqrt(np.mean(np.square(list(per.values()))))),
        per_recording_nrmsd_pct=per, model_deg=models, nfev=int(sol.nfev), success=bool(sol.success),
        message=str(sol.message),
    )
