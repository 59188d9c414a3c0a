"""Free swings of the shank: every release after a stimulation burst and every fall without stimulation is a
pendulum test of the knee (Wartenberg's test), whose frequency and damping the leg's joint must reproduce.

A swing is fitted with the linearised pendulum's free response, a damped oscillation about a rest angle,
``angle = rest + A exp(-zeta w_n t) cos(w_d t + phi)`` with ``w_d = w_n sqrt(1 - zeta^2)`` = 2 pi ``hz``; a
segment that does not oscillate, or is too short to show a period, is skipped with the reason, never fitted.
The model's swing is the same form fitted to the leg simulated with no stimulation from the swing's recorded
start (displacement from rest and velocity), on the same window, so that the two compare like for like.

``joint_from_swings`` sets the joint's stiffness about rest (the leg file's ``static_torque_nm``, the K of
SPEC 2's ``K sin(theta_r)``: gravity and any passive elastic torque about rest, which the swings cannot tell
apart) and viscosity (``viscosity_nms``) so that the model swings as measured. The inertia J is kept from
anthropometry: an angle shows only the ratios K/J and B/J, never J itself.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from fes_gym.io import Protocol, measured_samples, true_runs
from fes_gym.model import LegParams
from fes_gym.model.layout import OMEGA
from fes_gym.simulator import initial_state, simulate

MIN_REST_S = 1.5  # a release counts when both PW stay 0 this long (the swing needs a period or more)
SETTLE_S = 0.5  # the fit starts at the first turning point this long after the last pulse: the muscle's
# force and stiffness decay at Ur (3 /s, SPEC 3): earlier, they still pull (the model's own swing reads 2 % slower)
MAX_WINDOW_S = 6.0  # a swing is fitted over at most this long: later, the rest's slow wander dominates
MIN_WINDOW_S = 1.0
# what makes a segment a swing (plausible values, not tuned on any recording): the form explains 90 % of
# its variance, it shows a period and two turning points above the noise, and its amplitude is 10x the misfit
MIN_R2 = 0.9
MIN_CYCLES = 1.0
MIN_TURNING_POINTS = 2
MIN_AMPLITUDE_RATIO = 10.0
MAX_DAMPING_RATIO = 0.6  # beyond, a decaying exponential fits as well: the frequency is not measured
HZ_RANGE = (0.2, 5.0)  # a shank swinging about the knee (plausible bounds)
SMOOTH_S = 0.15  # Savitzky-Golay window for the turning points and the start velocity
ONSET_FRACTION = 0.1  # a fall starts where the speed first exceeds this fraction of its peak
WHY_INERTIA = ("the shank's inertia is kept from anthropometry: a swing shows only K/J and B/J, not J; "
               "K is the joint's whole stiffness about rest (gravity and passive elastic torque together)")


@dataclass
class OscillationFit:
    """A damped oscillation fitted to one window: ``angle = rest + A exp(-zeta w_n t) cos(w_d t + phi)``.

    hz: the damped frequency w_d / 2 pi; damping_ratio: zeta; amplitude_deg: A at the window's start;
    r2: share of the window's variance the form explains; residual_rms_deg: the misfit; cycles: periods in
    the window; turning_points: extrema of the angle that stand above the misfit; reason: why the window
    is not a swing (None when it is)."""

    hz: float
    damping_ratio: float
    rest_deg: float
    amplitude_deg: float
    phase_rad: float
    r2: float
    residual_rms_deg: float
    cycles: float
    turning_points: int
    reason: str | None = None

    @property
    def ok(self) -> bool:
        return self.reason is None

    @property
    def natural_hz(self) -> float:
        return self.hz / math.sqrt(1.0 - self.damping_ratio**2)

    def curve_deg(self, t_s: np.ndarray) -> np.ndarray:
        """The fitted angle at times from the window's start."""
        w_d = 2.0 * math.pi * self.hz
        decay = self.damping_ratio * 2.0 * math.pi * self.natural_hz
        return self.rest_deg + self.amplitude_deg * np.exp(-decay * t_s) * np.cos(w_d * t_s + self.phase_rad)


@dataclass
class FreeSwing:
    """One free swing: where it is, its recorded start, the measured fit and the model's (None until added)."""

    trial: str
    kind: str  # "release" (after a burst) or "fall" (no stimulation before it)
    t_start_s: float
    t_end_s: float
    displacement_deg: float  # angle at the start less the fitted rest
    velocity_deg_s: float
    measured: OscillationFit
    model: OscillationFit | None = None

    def to_json(self) -> dict:
        """SPEC 7's ``free_swings`` entry."""
        model = self.model
        return {"trial": self.trial, "t_start_s": round(self.t_start_s, 4), "kind": self.kind,
                "amplitude_deg": round(self.measured.amplitude_deg, 4),
                "measured_hz": self.measured.hz, "measured_damping_ratio": self.measured.damping_ratio,
                "model_hz": model.hz if model else None, "model_damping_ratio": model.damping_ratio if model else None}


@dataclass
class FreeSwings:
    """What ``find_free_swings`` found: the swings fitted, and (t_start_s, reason) for each segment skipped."""

    swings: list[FreeSwing] = field(default_factory=list)
    skipped: list[tuple[float, str]] = field(default_factory=list)


def _design(t_s: np.ndarray, hz: float, zeta: float) -> np.ndarray:
    w_d = 2.0 * math.pi * hz
    decay = np.exp(-zeta * w_d / math.sqrt(1.0 - zeta**2) * t_s)
    return np.column_stack([np.ones_like(t_s), decay * np.cos(w_d * t_s), decay * np.sin(w_d * t_s)])


def _turning_points(velocity: np.ndarray) -> np.ndarray:
    """Indices of the samples where the velocity has changed sign since the one before."""
    return np.flatnonzero(np.sign(velocity[1:]) * np.sign(velocity[:-1]) < 0) + 1


def _smoothed(t_s: np.ndarray, angle_deg: np.ndarray, deriv: int) -> np.ndarray:
    dt_s = float(np.median(np.diff(t_s)))
    n = max(5, int(round(SMOOTH_S / dt_s)) | 1)
    if angle_deg.size <= n:
        return np.gradient(angle_deg, t_s) if deriv else angle_deg.copy()
    return savgol_filter(angle_deg, n, 2, deriv=deriv, delta=dt_s)


def fit_damped_oscillation(t_s, angle_deg) -> OscillationFit:
    """Least squares of the damped oscillation on a window (times from its start, in s); the linear part
    (rest, amplitude, phase) is solved exactly for each frequency and damping ratio, from a few starts."""
    t = np.asarray(t_s, float) - float(t_s[0])
    y = np.asarray(angle_deg, float)
    velocity = _smoothed(t, y, 1)
    turns = t[_turning_points(velocity)]
    hz0 = 0.5 / float(np.median(np.diff(turns))) if turns.size >= 2 else 1.0
    hz0 = float(np.clip(hz0, *HZ_RANGE))

    def residual(u):
        x = _design(t, u[0], u[1])
        return x @ np.linalg.lstsq(x, y, rcond=None)[0] - y

    best = None
    for hz in (0.8 * hz0, hz0, 1.25 * hz0):
        for zeta in (0.05, 0.2, 0.45):
            u0 = (float(np.clip(hz, *HZ_RANGE)), zeta)
            sol = least_squares(residual, u0, bounds=([HZ_RANGE[0], 0.0], [HZ_RANGE[1], 0.9]), x_scale=(hz0, 0.1))
            if best is None or sol.cost < best.cost:
                best = sol
    hz, zeta = (float(v) for v in best.x)
    rest, a, b = np.linalg.lstsq(_design(t, hz, zeta), y, rcond=None)[0]
    rms = float(np.sqrt(np.mean(best.fun**2)))
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - 2.0 * best.cost / ss if ss > 0 else 0.0
    above = np.abs(y - rest) > 3.0 * rms
    fit = OscillationFit(hz=hz, damping_ratio=zeta, rest_deg=float(rest), amplitude_deg=float(math.hypot(a, b)),
                         phase_rad=float(math.atan2(-b, a)), r2=r2, residual_rms_deg=rms, cycles=hz * float(t[-1]),
                         turning_points=int(np.sum(above[_turning_points(velocity)])))
    fit.reason = _not_a_swing(fit)
    return fit


def _not_a_swing(fit: OscillationFit) -> str | None:
    if fit.cycles < MIN_CYCLES:
        return f"too short: {fit.cycles:.2f} periods (needs {MIN_CYCLES:g})"
    if fit.damping_ratio > MAX_DAMPING_RATIO:
        return f"not oscillating: damping ratio {fit.damping_ratio:.2f} > {MAX_DAMPING_RATIO:g}"
    if fit.amplitude_deg < MIN_AMPLITUDE_RATIO * fit.residual_rms_deg:
        return (f"not oscillating: amplitude {fit.amplitude_deg:.3g} deg below {MIN_AMPLITUDE_RATIO:g}x the misfit "
                f"{fit.residual_rms_deg:.3g} deg")
    if fit.turning_points < MIN_TURNING_POINTS:
        return f"not oscillating: {fit.turning_points} turning point(s) above the misfit"
    if fit.r2 < MIN_R2:
        return f"not a damped oscillation: R^2 {fit.r2:.2f} < {MIN_R2:g}"
    return None


def _stretches(rec: Protocol, min_rest_s: float) -> list[tuple[int, int]]:
    """[i0, i1) of every run of samples with no pulse on either muscle lasting at least min_rest_s."""
    off = (rec.pw_q_us <= 0) & (rec.pw_h_us <= 0)
    return [(a, b) for a, b in true_runs(off) if rec.t_s[b - 1] - rec.t_s[a] >= min_rest_s]


def _swing_start(t_s, velocity, i0: int, i1: int, release: bool) -> int | None:
    """The first turning point after the release has settled, or after a fall's onset (its first
    half-swing may still hold the hand that let it go)."""
    if release:
        start = int(np.searchsorted(t_s, t_s[i0] + SETTLE_S))
    else:
        speed = np.abs(velocity[i0:i1])
        moving = np.flatnonzero(speed > ONSET_FRACTION * speed.max()) if speed.max() > 0 else []
        start = i0 + int(moving[0]) if len(moving) else i0
    turns = _turning_points(velocity[start:i1])
    return start + int(turns[0]) if turns.size else None


def find_free_swings(rec: Protocol, trial: str | None = None, *, min_rest_s: float = MIN_REST_S,
                     max_window_s: float = MAX_WINDOW_S) -> FreeSwings:
    """Every free swing of a recording (SPEC 5, with the measured angle): each stretch of at least
    ``min_rest_s`` with no pulse, after a burst (a release) or with none before (a fall), fitted from its first
    turning point for at most ``max_window_s``. Samples in the recording's angle gaps are not fitted."""
    if rec.knee_angle_deg is None:
        raise ValueError(f"{rec.path}: no measured knee angle: no free swing to find")
    name = trial or rec.path or "recording"
    t, y = rec.t_s, rec.knee_angle_deg
    velocity = _smoothed(t, y, 1)
    smooth = _smoothed(t, y, 0)
    measured = measured_samples(rec)
    out = FreeSwings()
    for i0, i1 in _stretches(rec, min_rest_s):
        start = _swing_start(t, velocity, i0, i1, release=i0 > 0)
        if start is None or t[i1 - 1] - t[start] < MIN_WINDOW_S:
            out.skipped.append((float(t[i0]), f"too short: no {MIN_WINDOW_S:g} s after a turning point"))
            continue
        end = int(np.searchsorted(t, min(t[i1 - 1], t[start] + max_window_s), side="right"))
        keep = measured[start:end]
        fit = fit_damped_oscillation(t[start:end][keep], y[start:end][keep])
        if not fit.ok:
            out.skipped.append((float(t[start]), fit.reason))
            continue
        out.swings.append(FreeSwing(trial=name, kind="release" if i0 > 0 else "fall", t_start_s=float(t[start]),
                                    t_end_s=float(t[end - 1]), displacement_deg=float(smooth[start] - fit.rest_deg),
                                    velocity_deg_s=float(velocity[start]), measured=fit))
    return out


def simulated_swing_deg(leg: LegParams, t_s, displacement_deg: float, velocity_deg_s: float) -> np.ndarray:
    """The leg's angle (deg) with no stimulation, from ``displacement_deg`` off its rest angle theta0 and
    ``velocity_deg_s``, muscles slack (no force), at times ``t_s`` from the swing's start."""
    state = initial_state(leg, math.degrees(leg.theta0_rad) + displacement_deg)
    state.x[OMEGA] = math.radians(velocity_deg_s)
    t = np.asarray(t_s, float) - float(t_s[0])
    zero = np.zeros_like(t)
    return simulate(leg, t, zero, zero, state=state).theta_deg


def model_swing(leg: LegParams, swing: FreeSwing, dt_s: float = 0.01) -> OscillationFit:
    """The model's swing on the measured swing's window: simulated from its start, fitted with the same form."""
    t = np.arange(0.0, swing.t_end_s - swing.t_start_s + dt_s / 2, dt_s)
    return fit_damped_oscillation(t, simulated_swing_deg(leg, t, swing.displacement_deg, swing.velocity_deg_s))


def add_model(swings: list[FreeSwing], leg: LegParams) -> list[FreeSwing]:
    """Each swing with the model's fit beside the measured one."""
    return [replace(s, model=model_swing(leg, s)) for s in swings]


@dataclass
class JointEstimate:
    """The joint that swings as measured: ``static_torque_nm`` (K, stiffness about rest), ``viscosity_nms``
    (B), at the kept ``inertia_kgm2``; measured_* the swings' amplitude-weighted median, model_* the model's
    after the estimate; swings: each with the estimated leg's fit; why: the inertia's note."""

    static_torque_nm: float
    viscosity_nms: float
    inertia_kgm2: float
    measured_hz: float
    measured_damping_ratio: float
    model_hz: float
    model_damping_ratio: float
    swings: list[FreeSwing]
    iterations: int
    why: str = WHY_INERTIA

    def leg(self, leg: LegParams) -> LegParams:
        return replace(leg, inertia_kgm2=self.inertia_kgm2, static_torque_nm=self.static_torque_nm,
                       viscosity_nms=self.viscosity_nms)


MIN_TREND_SWINGS = 3  # an amplitude trend needs this many swings ...
MIN_TREND_SPAN = 3.0  # ... whose amplitudes span at least this factor


SWING_KEYS = ("measured_hz", "measured_damping_ratio", "model_hz", "model_damping_ratio")


def comparable(swing: dict) -> bool:
    """Whether a ``free_swings`` entry holds a measured and a model swing to compare: each of ``SWING_KEYS`` a finite
    number > 0 (the model's are None where it did not swing; a NaN or a negative one would reach a log or a ratio)."""
    return all(_positive(swing.get(key)) for key in SWING_KEYS)


def _positive(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and 0 < value < math.inf


def amplitude_trend(swings: list[dict]) -> dict | None:
    """How the swings' frequency and damping ratio change with their amplitude (SPEC 7 ``free_swings`` entries): the
    exponent of each as a power of the amplitude (a least-squares slope of log on log), measured and as the model
    swings them; None with fewer than MIN_TREND_SWINGS swings or amplitudes spanning less than MIN_TREND_SPAN. A
    linear joint swings at one frequency and damping ratio whatever the amplitude (exponents ~0, the gravity term's
    sine aside); relaxed muscle is stiffer in small movements (its short-range stiffness) and friction damps them
    more, which the angle alone cannot tell apart."""
    rows = [s for s in swings if comparable(s) and _positive(s.get("amplitude_deg"))]
    amp = np.array([s["amplitude_deg"] for s in rows], float)
    if len(rows) < MIN_TREND_SWINGS or amp.max() < MIN_TREND_SPAN * amp.min():
        return None
    log_amp = np.log(amp)

    def exponent(key: str) -> float:
        return round(float(np.polyfit(log_amp, np.log([s[key] for s in rows]), 1)[0]), 4)

    return {"swings": len(rows), "amplitude_range_deg": [round(float(amp.min()), 3), round(float(amp.max()), 3)],
            **{f"{key}_exponent": exponent(key) for key in SWING_KEYS}}


def weighted_median(values, weights) -> float:
    """The value below which half the total weight lies."""
    order = np.argsort(values)
    v, w = np.asarray(values, float)[order], np.asarray(weights, float)[order]
    cum = np.cumsum(w)
    return float(v[np.searchsorted(cum, 0.5 * cum[-1])])


def joint_from_swings(swings: list[FreeSwing], leg: LegParams, *, inertia_kgm2: float | None = None,
                      rtol: float = 0.01, max_iterations: int = 10) -> JointEstimate:
    """K and B of the leg's joint such that its simulated swings match the measured ones.

    The swings are summarised by their amplitude-weighted median frequency and damping ratio: a real knee is
    stiffer in small swings (1-2 deg) than in large ones, and the motion the model must reproduce is the large.
    Start: the linear pendulum, ``K = J w_n^2``, ``B = 2 zeta J w_n``; then the model's own swings (the sine of
    the gravity term, the amplitudes of each swing) correct it until the medians agree within rtol."""
    if not swings:
        raise ValueError("no free swing to estimate the joint from")
    j = leg.inertia_kgm2 if inertia_kgm2 is None else inertia_kgm2
    weights = [s.measured.amplitude_deg for s in swings]
    hz = weighted_median([s.measured.hz for s in swings], weights)
    zeta = weighted_median([s.measured.damping_ratio for s in swings], weights)
    w_n = 2.0 * math.pi * hz / math.sqrt(1.0 - zeta**2)
    k, b = j * w_n**2, 2.0 * zeta * j * w_n
    for it in range(1, max_iterations + 1):
        fitted = add_model(swings, replace(leg, inertia_kgm2=j, static_torque_nm=k, viscosity_nms=b))
        model_hz = weighted_median([s.model.hz for s in fitted], weights)
        model_zeta = weighted_median([s.model.damping_ratio for s in fitted], weights)
        if (abs(hz / model_hz - 1.0) < rtol and abs(zeta / model_zeta - 1.0) < rtol) or it == max_iterations:
            break
        k_new = k * (hz / model_hz) ** 2
        b = b * zeta / max(model_zeta, 1e-6) * math.sqrt(k_new / k)  # zeta = B / (2 sqrt(K J))
        k = k_new
    return JointEstimate(static_torque_nm=k, viscosity_nms=b, inertia_kgm2=j, measured_hz=hz,
                         measured_damping_ratio=zeta, model_hz=model_hz, model_damping_ratio=model_zeta,
                         swings=fitted, iterations=it)
