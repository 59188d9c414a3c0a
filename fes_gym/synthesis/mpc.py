"""Online synthesis: receding-horizon re-synthesis (MPC) that re-estimates the quadriceps' force scale.

The paper names online synthesis as the way past time-varying muscles (Sect. 4); this is it on our
model. Every control interval the controller (1) corrects its internal model's knee angle and
velocity to the measured ones, (2) re-estimates a factor on the quadriceps' force scale (its muscle model's
``force_key``, ``problem.QuadricepsForce``: Fcm and Kcm for Huxley, as fatigue scales both, SPEC 2; A_rest and A
for Ding) from the measured angles of the last ``estimation_window_s`` by one damped Gauss-Newton step, and
(3) re-solves Eq. 11/18 over the next ``horizon_s`` (blocks of ``block_s``), warm-started from the previous plan,
with a few Gauss-Newton iterations. It applies the first block.
Horizon, block, window and iteration counts are plausible choices, not the paper's.

It plans with the leg's own muscle model (``problem.pattern_model``: Huxley's compiled batch, or another model's
rollouts through the seam, ``fes_gym.model.muscles``); ``run_closed_loop`` drives a plant of either.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from fes_gym import criteria
from fes_gym.model import PW_SAFETY_LIMIT_US, LegParams
from fes_gym.model.layout import OMEGA, THETA
from fes_gym.model.limits import InputError, check_range
from fes_gym.simulator import Stepper
from fes_gym.synthesis.problem import QUADRICEPS, pattern_model
from fes_gym.synthesis.pulses import OnOff, Solve, deliverable, least_squares_on, threshold_z
from fes_gym.synthesis.runtime import single_threaded
from fes_gym.synthesis.strategies import INIT_FRACTION, WEIGHTINGS, Weights, tracking_cost, tracking_residuals

CONTROL_DT_RANGE_S = (1e-3, 10.0)  # plausible: a pulse period at 100 Hz is 10 ms
DURATION_RANGE_S = (1e-3, 3600.0)  # horizon, block, window, a closed-loop run
FCM_SCALE_RANGE = (1e-3, 100.0)  # a factor on the force: 0 or below is no muscle, NaN no estimate


class MPCController:
    """Receding-horizon FES controller with online re-estimation of the quadriceps' force scale.

    Interface (what ``agents.mpc.MPCPolicy`` wraps):

    - ``MPCController(leg_model, reference_fn, ...)``: ``leg_model`` is the model it plans with (e.g.
      the first-identified leg); ``reference_fn(t_s_array) -> theta_deg_array`` is the desired angle.
    - ``reset()``: back to t = 0 with the leg at rest and the force factor at 1.
    - ``act(t_s, measured_theta_deg, measured_dtheta_deg_s) -> (pw_q_us, pw_h_us)``: call once per
      control interval, at t_s = k * control_dt_s (pulse instants), with the measurement at t_s; returns
      the PW to hold until the next call, always 0 or within [PW_min, PW_max] (hamstrings 0 unless
      ``muscles`` includes them).

    ``fcm_scale`` is the current estimate of the factor on the quadriceps' force scale (Fcm for Huxley, A_rest for
    Ding; named for the paper's Fcm); ``replan_ms`` records the time of every re-plan.
    """

    def __init__(self, leg_model: LegParams, reference_fn: Callable[[np.ndarray], np.ndarray], *,
                 muscles=(QUADRICEPS,), horizon_s: float = 1.2, block_s: float = 0.2, control_dt_s: float = 0.05,
                 weights: Weights = WEIGHTINGS[1], estimate_fcm: bool = True, estimation_window_s: float = 1.0,
                 max_batches: int = 4, fcm_scale_bounds=(0.1, 5.0)):
        _check_times(control_dt_s, horizon_s=horizon_s, block_s=block_s, estimation_window_s=estimation_window_s)
        lo, hi = (check_range("MPC fcm_scale_bounds", b, FCM_SCALE_RANGE) for b in fcm_scale_bounds)
        if not lo <= hi:  # np.clip would return hi: the estimate pinned there, silently
            raise InputError(f"MPC fcm_scale_bounds = {tuple(fcm_scale_bounds)}: the lower bound is above the upper")
        if isinstance(max_batches, bool) or not isinstance(max_batches, int) or max_batches < 1:
            raise InputError(f"MPC max_batches = {max_batches!r}: must be a whole number >= 1")
        if round(horizon_s / block_s) < 1:
            raise InputError(f"MPC horizon_s = {horizon_s:g} s: shorter than one block of {block_s:g} s")
        self.leg = leg_model
        self.reference_fn = reference_fn
        self.muscles = tuple(muscles)
        self.control_dt_s = control_dt_s
        self.weights = weights
        self.estimate_fcm = estimate_fcm
        self.window = max(1, round(estimation_window_s / control_dt_s))
        self.max_batches = max_batches
        self.fcm_scale_bounds = (lo, hi)
        self.model = pattern_model(leg_model, round(horizon_s / block_s), block_s, muscles=self.muscles)
        self._stepper = Stepper(leg_model, control_dt_s=control_dt_s)
        self._probe = Stepper(leg_model, control_dt_s=control_dt_s)
        self.reset()

    def reset(self) -> None:
        self._stepper.reset()
        self.fcm_scale = 1.0
        self.z = np.full(self.model.n_vars, INIT_FRACTION)
        self._history = deque(maxlen=self.window)  # (state at the interval start, command), oldest first
        self._measured = deque(maxlen=self.window)  # measured angle (rad) at each interval end
        self._started = False
        self.replan_ms: list[float] = []
        self.fcm_scale_log: list[tuple[float, float]] = []

    def _set_scale(self, stepper: Stepper, scale: float) -> None:
        """The stepper's quadriceps force (its kernel vector's and its state's) at ``scale`` times the model's."""
        self.model.quadriceps_force.scale_params(stepper.p, scale)
        self.model.quadriceps_force.scale_state(stepper.state.x, scale)

    def _estimate(self) -> None:
        """One damped Gauss-Newton step on the force factor: measured vs predicted angles over the window."""
        if len(self._history) < self.window:
            return
        pred = []
        for scale in (self.fcm_scale, self.fcm_scale * 1.05):
            self._probe.reset(state=self._history[0][0])
            self._set_scale(self._probe, scale)
            theta = []
            for _, (pq, ph) in self._history:
                theta.append(self._probe.step(pq, ph).x[THETA])
            pred.append(np.asarray(theta))
        sens = (pred[1] - pred[0]) / (0.05 * self.fcm_scale)
        err = np.asarray(self._measured) - pred[0]
        info = float(sens @ sens)
        if info < 1e-6:  # muscle (nearly) silent over the window: its force not observable
            return
        step = float(sens @ err) / (info + 1e-4)
        lo, hi = self.fcm_scale_bounds
        self.fcm_scale = float(np.clip(self.fcm_scale + 0.5 * step, lo, hi))

    def _solve(self, ref: np.ndarray) -> Solve:
        """A few Gauss-Newton iterations of Eq. 11/18 over the on samples (``pulses.Solve``); converged
        means a finite plan (the iteration limit is the design here)."""
        model, weights, cache = self.model, self.weights, {}

        def evaluate(z):
            if cache.get("z") is None or not np.array_equal(cache["z"], z):
                cache["z"], cache["ev"] = z.copy(), model.evaluate(z)
            return cache["ev"]

        def residuals(z):
            return tracking_residuals(evaluate(z).nominal, ref, weights)

        def jacobian(z, on):
            ev = evaluate(z)
            return ev.jacobian(tracking_residuals(ev.nominal, ref, weights),
                               tracking_residuals(ev.perturbed, ref, weights))[:, on]

        def solve(onoff: OnOff, z_start: np.ndarray):
            try:
                z, res = least_squares_on(least_squares, onoff, z_start, residuals, jacobian, method="trf",
                                          max_nfev=self.max_batches, ftol=1e-4, xtol=1e-4)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError):  # e.g. non-finite residuals
                return z_start, False, "solver error"
            ok = bool(np.all(np.isfinite(z))) and (res is None or np.isfinite(res.cost))
            return z, ok, "no sample delivered" if res is None else str(res.message)
        return solve

    def _plan(self, ref: np.ndarray) -> np.ndarray:
        """The next plan: every block at 0 or >= PW_min (``pulses``: one round of switches, one single switch
        re-solved at most, to keep the re-plan short)."""
        solve = self._solve(ref)
        # The first delivered pulse already recruits alpha(0+) > 0: from a plan at 0 the forward
        # difference sees that jump in effort and almost no gain in angle, so a warm start at 0 can stay
        # there while the reference moves away. Where the warm start is below the synthesis' start level,
        # a second solve from that level (raised to INIT_FRACTION) runs too; the lower cost wins.
        starts = [self.z]
        raised = np.maximum(self.z, INIT_FRACTION)
        if np.any(raised > self.z):
            starts.append(raised)
        best, best_cost = None, np.inf
        for z0 in starts:
            z, ok, _ = solve(OnOff.everything(self.model.n_vars), z0)
            traj = self.model.evaluate(z, with_gradient=False).nominal
            cost = float(tracking_cost(traj, ref, self.weights)) if ok else np.inf
            if cost < best_cost:
                best, best_cost = z, cost
        if best is not None:
            active = deliverable(self.model, best, solve, lambda traj: tracking_residuals(traj, ref, self.weights),
                                 max_rounds=1, max_tried=1)
            if active.converged and np.all(np.isfinite(active.z)):
                return active.z
        # every solve failed: keep the previous plan, each block at the nearer of 0 and PW_min or above it
        z_min = threshold_z(self.model)
        return np.where(self.z >= 0.5 * z_min, np.clip(self.z, z_min, 1.0), 0.0)

    def act(self, t_s: float, measured_theta_deg: float, measured_dtheta_deg_s: float) -> tuple[float, float]:
        """The PW (us) of each muscle for the next control interval, re-planned from the measurement (thread
        pools: the caller's; a re-plan is fastest under ``runtime.single_threaded()``)."""
        t0 = time.perf_counter()
        state = self._stepper.state
        valid = math.isfinite(measured_theta_deg) and math.isfinite(measured_dtheta_deg_s)
        if not valid:  # a lost measurement: plan from the internal model's prediction instead
            measured_theta_deg, measured_dtheta_deg_s = math.degrees(state.x[THETA]), math.degrees(state.x[OMEGA])
        if self._started:
            self._measured.append(math.radians(measured_theta_deg))
            if self.estimate_fcm and valid:
                self._estimate()
        self._set_scale(self._stepper, self.fcm_scale)
        state.x[THETA] = math.radians(measured_theta_deg)
        state.x[OMEGA] = math.radians(measured_dtheta_deg_s)
        self.model.set_state(state)
        self.model.set_fcm_scale(self.fcm_scale)
        ref = np.asarray(self.reference_fn(t_s + self.model.t_s), float)
        if not np.all(np.isfinite(ref)):  # its residuals NaN: every solve fails, and the plan is kept silently
            raise ValueError(f"MPC reference at t = {t_s:g} s: not finite angles")
        self.z = self._plan(ref)
        pw_q_blocks, pw_h_blocks = self.model.samples_us(self.z)
        pw_q = float(np.clip(pw_q_blocks[0], 0.0, self.leg.pw_max_us))
        pw_h = float(np.clip(pw_h_blocks[0], 0.0, self.leg.pw_max_us))
        assert 0.0 <= pw_q <= self.leg.pw_max_us and 0.0 <= pw_h <= self.leg.pw_max_us
        assert all(pw == 0.0 or pw >= self.leg.pw_min_us for pw in (pw_q, pw_h))
        self._history.append((state.copy(), (pw_q, pw_h)))
        self._stepper.step(pw_q, pw_h)  # the internal model's prediction for the next measurement
        self._started = True
        self.fcm_scale_log.append((t_s, self.fcm_scale))
        self.replan_ms.append((time.perf_counter() - t0) * 1e3)
        return pw_q, pw_h


@dataclass
class ClosedLoopRun:
    """A run of a policy on a plant, sampled at every control instant (degrees, us); ``mu_q`` is the quadriceps'
    fitness in its muscle model's terms (``simulate``'s mu_q: Huxley's mu, Ding's A / A_rest)."""

    t_s: np.ndarray
    theta_deg: np.ndarray
    reference_deg: np.ndarray
    pw_q_us: np.ndarray
    pw_h_us: np.ndarray
    mu_q: np.ndarray

    @property
    def nrmsd_pct(self) -> float:
        return criteria.nrmsd(self.theta_deg, self.reference_deg)


def run_closed_loop(plant: LegParams, act: Callable[[float, float, float], tuple[float, float]],
                    reference_fn: Callable[[np.ndarray], np.ndarray], duration_s: float, *,
                    control_dt_s: float = 0.05, fatigue=None) -> ClosedLoopRun:
    """Drive ``plant`` with ``act(t_s, theta_deg, dtheta_deg_s)`` every control interval (an
    ``MPCController.act``, or an open-loop pattern's lookup) and record the angle and the quadriceps' fitness at
    each instant; the whole run under ``runtime.single_threaded()``. The plant's muscles follow any model."""
    _check_times(control_dt_s, duration_s=duration_s)
    limit_us = min(plant.pw_max_us, PW_SAFETY_LIMIT_US)  # a plant's own limit may be a recording's, up to 1000 us
    plant_stepper = Stepper(plant, control_dt_s=control_dt_s, fatigue=fatigue)
    n = round(duration_s / control_dt_s)
    t = np.arange(n + 1) * control_dt_s
    theta = np.empty(n + 1)
    mu = np.empty(n + 1)
    pw = np.zeros((n + 1, 2))
    with single_threaded():
        for k in range(n + 1):
            x = plant_stepper.state.x
            theta[k], mu[k] = math.degrees(x[THETA]), plant_stepper.muscles.torques_fitness(x, plant_stepper.p)[2]
            if k == n:
                break
            pw[k] = act(t[k], theta[k], math.degrees(x[OMEGA]))
            if not (0.0 <= pw[k].min() and pw[k].max() <= limit_us):  # NaN fails too
                raise ValueError(f"act at t = {t[k]:g} s gave PW {pw[k].tolist()} us: must be within [0, "
                                 f"{limit_us:g}] us")
            plant_stepper.step(pw[k, 0], pw[k, 1])
    pw[n] = pw[n - 1]
    return ClosedLoopRun(t, theta, np.asarray(reference_fn(t), float), pw[:, 0], pw[:, 1], mu)


def _check_times(control_dt_s: float, **durations_s: float) -> None:
    """The control interval and the other durations (s) finite and within plausible ranges: 0 divided, NaN was
    'cannot convert float NaN to integer'."""
    check_range("control_dt_s", control_dt_s, CONTROL_DT_RANGE_S, "s")
    for name, value in durations_s.items():
        check_range(name, value, DURATION_RANGE_S, "s")


def pattern_policy(pw_q_us: np.ndarray, pw_h_us: np.ndarray, sample_s: float) -> Callable:
    """An open-loop pattern (PW per sample) as an ``act`` function: ignores the measurement."""
    def act(t_s, theta_deg, dtheta_deg_s):
        i = min(int(math.floor(t_s / sample_s + 1e-9)), len(pw_q_us) - 1)
        return float(pw_q_us[i]), float(pw_h_us[i])
    return act
