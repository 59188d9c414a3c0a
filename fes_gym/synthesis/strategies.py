"""The paper's synthesis strategies (Sect. 2.2, Eqs. 10-14) and the reduced system (Sect. 2.3, Eq. 18).

Every solve starts at 10 % of PW_max (Sect. 2.2.1), uses forward-difference gradients from batched
rollouts (``problem.PatternModel``), then decides which samples are delivered (``pulses``: each at 0
or at >= the leg's PW_min) and returns a ``SynthesisResult``. Its PW are clipped to [0, PW_max] and
rounded to 0.01 us (PW_min rounded up), so the reported criteria are those of the pattern as written.
A solve that did not converge (or broke a constraint) has ``success = False``; ``write_pattern``
refuses it.

Every strategy plans for a leg of either muscle model (``fes_gym.model.muscles``): the Huxley muscle's rollouts
are its compiled batch (``problem.PatternModel``), another model's its own kernel (``problem.SeamPatternModel``,
slower).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
from scipy.optimize import least_squares, minimize

from fes_gym import criteria
from fes_gym.errors import SolveFailed
from fes_gym.io import write_protocol
from fes_gym.model import LegParams
from fes_gym.model.muscles import muscle_model_of
from fes_gym.simulator import SimResult, simulate
from fes_gym.synthesis.problem import (
    HAMSTRINGS,
    QUADRICEPS,
    SAMPLE_DT_S,
    Evaluation,
    PatternModel,
    Trajectories,
    pattern_model,
    protocol_from_samples,
    trapezoid_weights_s,
)
from fes_gym.synthesis.pulses import PW_WRITTEN_DECIMALS, OnOff, Solve, deliverable, least_squares_on, threshold_z

T_END_S = 5.0  # SPEC 4 complete-system task: 90 deg -> 30 deg in 5 s
N_SAMPLES = 20  # Sect. 2.2.1: n = 20 per muscle, 0.25 s each
START_DEG, TARGET_DEG = 90.0, 30.0
INIT_FRACTION = 0.10  # Sect. 2.2.1: PW initialised at 10 % of PW_max
RELAXED_TOL = 1e-3  # Gauss-Newton ftol/xtol of the continuous solve that precedes the on/off choice
REDUCED_SAMPLE_S = 0.25  # reduced system: the complete system's 0.25 s, hence 96 samples over 24 s


@dataclass(frozen=True)
class Weights:
    """Eq. 11 weight coefficients."""

    w_err: float = 1.0
    w_q: float = 1.0
    w_h: float = 1.0


WEIGHTINGS = {1: Weights(1.0, 1.0, 1.0), 2: Weights(1.0, 10.0, 10.0)}  # Sect. 3.1 weighting1, weighting2


@dataclass(frozen=True)
class Strategy3Limits:
    """Eq. 14 bounds. The paper gives no values: these are plausible ones (deg, deg/s)."""

    theta_min_deg: float = 25.0
    theta_max_deg: float = 91.0
    dtheta_max_deg_s: float = 60.0
    direction_slack_deg_s: float = 0.5  # sign(theta') may not be strictly kept at rest (theta' = 0)
    final_angle_tol_deg: float = 0.5
    final_velocity_tol_deg_s: float = 2.0
    every_rows: int = 3  # path constraints every 0.03 s: off the 0.05 s pulse period, so all of its ripple is seen
    path_tol: float = 2e-3  # numerical tolerance on the path constraints (deg, deg/s), on the pattern as written


class SynthesisFailed(SolveFailed):
    """A failed solve must never be written out as if it were a result."""


@dataclass
class SynthesisResult:
    """A synthesised pattern: PW per sample (us) of each muscle, and how the solve went."""

    strategy: str
    subject: str
    success: bool
    message: str
    pw_q_us: np.ndarray
    pw_h_us: np.ndarray
    sample_s: float
    n_iter: int
    n_rollout_batches: int
    solve_time_s: float
    cost: float
    reference_deg: np.ndarray | None = None  # on the 0.01 s grid, when the strategy tracks one
    weighting: int | None = None
    extra: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return len(self.pw_q_us) * self.sample_s

    def protocol(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t_s, pw_q_us, pw_h_us) on the 0.01 s grid: the pattern as a SPEC 5 protocol."""
        return protocol_from_samples(self.pw_q_us, self.pw_h_us, self.sample_s)


def _safe_samples(model: PatternModel, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Clip, round and check the PW of z; False when z was not finite (PW then 0: nothing delivered)."""
    z = np.asarray(z, float)
    finite = bool(np.all(np.isfinite(z)))
    pw_q, pw_h = model.samples_us(z if finite else np.zeros_like(z))
    pw_q, pw_h = (np.clip(np.round(pw, PW_WRITTEN_DECIMALS), 0.0, model.pw_max_us) for pw in (pw_q, pw_h))
    assert pw_q.min() >= 0 and pw_h.min() >= 0 and max(pw_q.max(), pw_h.max()) <= model.pw_max_us
    return pw_q, pw_h, finite


class _Cached:
    """Evaluate z once for fun, jac and constraints (scipy asks for them separately). The forward differences
    (a batch of rollouts, some 50 nominal ones) only when a Jacobian is asked for, and only in the variables of
    its mask ``columns`` (the delivered samples): a trial step the solver rejects costs one rollout."""

    def __init__(self, model: PatternModel):
        self.model = model
        self.ev = None
        self.n_batches = 0

    def __call__(self, z, columns: np.ndarray | None = None) -> Evaluation:
        z = np.clip(z, 0.0, 1.0)
        if self.ev is None or not np.array_equal(self.ev.z, z):
            self.ev = self.model.evaluate(z, with_gradient=False)
        if columns is not None and (self.ev.perturbed is None or not np.array_equal(self.ev.columns, columns)):
            self.model.perturb(self.ev, columns=columns)
            self.n_batches += 1
        return self.ev

    def jacobian(self, residuals_of: Callable) -> Callable:
        """``pulses.Jacobian`` of the residuals ``residuals_of(trajectories)``."""
        def jac(z, on):
            ev = self(z, on)
            return ev.jacobian(residuals_of(ev.nominal), residuals_of(ev.perturbed))
        return jac


def tracking_residuals(traj: Trajectories, reference_deg: np.ndarray, weights: Weights,
                       alpha_rows: tuple | None = None) -> np.ndarray:
    """Eq. 11 (Eq. 18 when alpha_h is 0) as residuals r with sum(r^2) = F_cost on the sample grid;
    angles in degrees (SPEC 4). ``alpha_rows``: the model's (``PatternModel.alpha_rows``), the same F_cost in
    a third of the residuals (the solvers' linear algebra grows with their number); None: one per row."""
    w = trapezoid_weights_s(traj.theta_deg.shape[-1])
    rows, w_alpha = (slice(None), w) if alpha_rows is None else alpha_rows
    return np.concatenate([np.sqrt(weights.w_err * w) * (traj.theta_deg - reference_deg),
                           np.sqrt(weights.w_q * w_alpha) * traj.alpha_q[..., rows],
                           np.sqrt(weights.w_h * w_alpha) * traj.alpha_h[..., rows]], axis=-1)


def tracking_cost(traj: Trajectories, reference_deg: np.ndarray, weights: Weights) -> np.ndarray:
    """Eq. 11 on the sample grid (one value per rollout)."""
    return np.sum(tracking_residuals(traj, reference_deg, weights) ** 2, axis=-1)


def effort_cost(traj: Trajectories, weights: Weights) -> np.ndarray:
    """Eq. 13 on the sample grid."""
    w = trapezoid_weights_s(traj.theta_deg.shape[-1])
    return (weights.w_q * traj.alpha_q**2 + weights.w_h * traj.alpha_h**2) @ w


def _least_squares(fun, z0, **kwargs):
    """scipy.optimize.least_squares behind one name, so tests can force a solver failure (thread pools:
    the caller's, see ``runtime``)."""
    return least_squares(fun, z0, **kwargs)


def _minimize(method, fun, z0, **kwargs):
    """scipy.optimize.minimize behind one name, so tests can force a solver failure."""
    return minimize(fun, z0, method=method, **kwargs)


def _lbfgsb_converged(res) -> bool:
    """Converged, or the line search stalled: with forward-difference gradients that is where descent
    stops at the gradient's own accuracy. An iteration limit or a numerical error is a failure."""
    return bool(res.success) or "ABNORMAL" in str(res.message)


def _tracking_solve(cache: _Cached, ref: np.ndarray, weights: Weights, solver: str, max_batches: int,
                    iterations: list, tol: float = 1e-6, alpha_rows: tuple | None = None) -> Solve:
    """Eq. 11 over the on samples of an ``OnOff`` (``pulses.Solve``); appends each solve's iterations."""
    def residuals(z):
        return tracking_residuals(cache(z).nominal, ref, weights, alpha_rows)

    jacobian = cache.jacobian(lambda traj: tracking_residuals(traj, ref, weights, alpha_rows))

    def cost_and_gradient(z, on):
        ev = cache(z, on)
        f = float(tracking_cost(ev.nominal, ref, weights))
        return f, ev.gradient(f, tracking_cost(ev.perturbed, ref, weights))

    def solve(onoff: OnOff, z_start: np.ndarray):
        if onoff.n_on == 0:
            return onoff.full(np.zeros(0)), True, "no sample delivered"
        if solver == "gauss-newton":
            z, res = least_squares_on(_least_squares, onoff, z_start, residuals, jacobian, method="trf", ftol=tol,
                                      xtol=tol, max_nfev=max_batches)
            iterations.append(int(res.njev or res.nfev))
            return z, res.status > 0, str(res.message)
        lb, ub = onoff.bounds()
        res = _minimize("L-BFGS-B", lambda sub: cost_and_gradient(onoff.full(sub), onoff.on), onoff.sub(z_start),
                        jac=True, bounds=list(zip(lb, ub)), options={"maxfun": max_batches, "maxiter": max_batches})
        iterations.append(int(res.nit))
        x = np.asarray(res.x, float)
        z = onoff.full(np.clip(x, onoff.z_min, 1.0) if np.all(np.isfinite(x)) else x)
        return z, _lbfgsb_converged(res), str(res.message)

    return solve


def synthesize_tracking(leg: LegParams, reference_deg: np.ndarray, *, n_samples: int = N_SAMPLES,
                        sample_s: float = T_END_S / N_SAMPLES, weights: Weights = WEIGHTINGS[1],
                        muscles=(QUADRICEPS, HAMSTRINGS), fatigue=None, solver: str = "gauss-newton",
                        max_batches: int = 200, strategy: str = "tracking",
                        z0: np.ndarray | None = None) -> SynthesisResult:
    """Minimise Eq. 11 (Eq. 18 with ``muscles=(QUADRICEPS,)``) over z = PW/PW_max in [0, 1], then over
    which samples are delivered (``pulses``: each 0 or >= the leg's PW_min).

    solver "gauss-newton": ``scipy.optimize.least_squares`` (trust-region reflective; Eq. 11 is a sum of
    squares, so J^T J from the batched forward-difference Jacobian is its Hessian model: ~15-20 rollout
    batches). solver "lbfgsb": the paper's quasi-Newton, L-BFGS-B, on the forward-difference gradient
    of the cost (several times more batches, and stops at a higher cost).
    """
    if solver not in ("gauss-newton", "lbfgsb"):
        raise ValueError(f"solver must be 'gauss-newton' or 'lbfgsb', got {solver!r}")
    model = pattern_model(leg, n_samples, sample_s, muscles=muscles, fatigue=fatigue)
    ref = np.asarray(reference_deg, float)
    if ref.shape != model.t_s.shape:
        raise ValueError(f"reference needs {model.t_s.size} samples on the {SAMPLE_DT_S} s grid, got {ref.shape}")
    cache = _Cached(model)
    start = np.full(model.n_vars, INIT_FRACTION) if z0 is None else np.clip(np.asarray(z0, float), 0.0, 1.0)
    iterations: list[int] = []
    t0 = time.perf_counter()
    solve = _tracking_solve(cache, ref, weights, solver, max_batches, iterations, alpha_rows=model.alpha_rows)
    # the continuous solve only tells which samples to deliver and where to start: converged loosely
    relaxed = _tracking_solve(cache, ref, weights, solver, max_batches, iterations, tol=RELAXED_TOL,
                              alpha_rows=model.alpha_rows)
    z_relaxed, relaxed_ok, _ = relaxed(OnOff.everything(model.n_vars), start)
    residuals_of = lambda traj: tracking_residuals(traj, ref, weights, model.alpha_rows)  # noqa: E731
    active = deliverable(model, z_relaxed, solve, residuals_of, jacobian=cache.jacobian(residuals_of))
    elapsed = time.perf_counter() - t0
    pw_q, pw_h, finite = _safe_samples(model, active.z)
    f0 = float(tracking_cost(model.evaluate(start, with_gradient=False).nominal, ref, weights))
    cost = active.merit
    ok = relaxed_ok and active.converged and finite and np.isfinite(cost) and cost <= f0
    return SynthesisResult(strategy, leg.name, ok, active.message, pw_q, pw_h, sample_s, sum(iterations),
                           cache.n_batches + active.n_batches, elapsed, cost, ref,
                           extra={"solver": solver, **active.summary()})


def strategy1(leg: LegParams, weighting: int = 1, **kwargs) -> SynthesisResult:
    """Sect. 2.2.2, first strategy: track the quintic 90 -> 30 deg in 5 s (Eq. 11)."""
    t = np.arange(round(T_END_S / SAMPLE_DT_S) + 1) * SAMPLE_DT_S
    r = synthesize_tracking(leg, criteria.quintic_reference(t, START_DEG, TARGET_DEG, T_END_S),
                            weights=WEIGHTINGS[weighting], strategy="strategy1", **kwargs)
    r.weighting = weighting
    return r


# Strategy 2 reference: quintic plus a correction that keeps zero angle, velocity and acceleration at both
# ends: theta = quintic + sum_k c_k phi_k, phi_k(tau) = 64 tau^3 (1 - tau)^3 (2 tau - 1)^k (max |phi_0| = 1).
N_REF_BASIS = 4


def _reference_basis(t_s: np.ndarray, t_end_s: float) -> np.ndarray:
    tau = np.clip(t_s / t_end_s, 0.0, 1.0)
    bump = 64.0 * tau**3 * (1.0 - tau) ** 3
    return np.stack([bump * (2.0 * tau - 1.0) ** k for k in range(N_REF_BASIS)])


def joint_power_cost(leg: LegParams, t_s: np.ndarray, theta_deg: np.ndarray) -> float:
    """Eq. 12: integral of |Gamma_a theta'| with Gamma_a = Tq - Th from inverse dynamics (Eq. 2), in J."""
    theta = np.radians(theta_deg)
    dtheta = np.gradient(theta, t_s)
    ddtheta = np.gradient(dtheta, t_s)
    theta_r = leg.theta0_rad - theta
    # Eq. 2 with theta_r = theta0 - theta: Tq - Th = -J theta'' - B theta' + K sin(theta_r)
    gamma_nm = -leg.inertia_kgm2 * ddtheta - leg.viscosity_nms * dtheta + leg.static_torque_nm * np.sin(theta_r)
    return float(np.abs(gamma_nm * dtheta) @ trapezoid_weights_s(t_s.size, t_s[1] - t_s[0]))


def optimal_reference(leg: LegParams, t_s: np.ndarray, start_deg: float = START_DEG, end_deg: float = TARGET_DEG,
                      t_end_s: float = T_END_S) -> tuple[np.ndarray, dict]:
    """Minimise Eq. 12 over smooth trajectories with the task's boundary conditions (Nelder-Mead on
    N_REF_BASIS coefficients; the quintic is the start)."""
    base = criteria.quintic_reference(t_s, start_deg, end_deg, t_end_s)
    phi = _reference_basis(t_s, t_end_s)

    def cost(c):
        return joint_power_cost(leg, t_s, base + c @ phi)

    simplex = np.vstack([np.zeros(N_REF_BASIS), 10.0 * np.eye(N_REF_BASIS)])  # 10 deg first steps
    res = minimize(cost, np.zeros(N_REF_BASIS), method="Nelder-Mead",
                   options={"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-9, "maxiter": 4000})
    info = {"coefficients_deg": res.x.tolist(), "eq12_j": float(res.fun), "eq12_quintic_j": cost(np.zeros(N_REF_BASIS)),
            "success": bool(res.success)}
    return base + res.x @ phi, info


def strategy2(leg: LegParams, weighting: int = 1, **kwargs) -> SynthesisResult:
    """Sect. 2.2.2, second strategy: the Eq. 12-optimal trajectory as reference, tracked with Eq. 11."""
    t = np.arange(round(T_END_S / SAMPLE_DT_S) + 1) * SAMPLE_DT_S
    t0 = time.perf_counter()
    ref, info = optimal_reference(leg, t)
    t_ref = time.perf_counter() - t0
    r = synthesize_tracking(leg, ref, weights=WEIGHTINGS[weighting], strategy="strategy2", **kwargs)
    r.weighting = weighting
    r.solve_time_s += t_ref
    r.extra["reference"] = info
    if not info["success"]:
        r.success, r.message = False, "reference optimisation (Eq. 12) did not converge"
    return r


@dataclass
class _Eq14:
    """Eq. 14's constraints of the complete-system task on a model's rollouts."""

    model: PatternModel
    limits: Strategy3Limits

    def eq(self, traj: Trajectories) -> np.ndarray:
        """Final angle and velocity (Eq. 14, first line), in units of their tolerances."""
        lim = self.limits
        return np.stack([(traj.theta_deg[..., -1] - TARGET_DEG) / lim.final_angle_tol_deg,
                         traj.dtheta_deg_s[..., -1] / lim.final_velocity_tol_deg_s], axis=-1)

    def band(self, traj: Trajectories) -> np.ndarray:
        """|eq| <= 1 as inequalities >= 0: exact equality is out of reach of forward-difference Jacobians
        of a non-smooth model."""
        e = self.eq(traj)
        return np.concatenate([1.0 - e, 1.0 + e], axis=-1)

    def ineq(self, traj: Trajectories) -> np.ndarray:
        """>= 0 (deg, deg/s): angle bounds, speed bound, one direction of movement."""
        lim = self.limits
        rows = np.arange(0, self.model.n_rows, lim.every_rows)
        th, om = traj.theta_deg[..., rows], traj.dtheta_deg_s[..., rows]
        direction = np.sign(TARGET_DEG - START_DEG)
        return np.concatenate([th - lim.theta_min_deg, lim.theta_max_deg - th, lim.dtheta_max_deg_s - np.abs(om),
                               lim.direction_slack_deg_s + direction * om], axis=-1)

    def check(self, z: np.ndarray) -> tuple[bool, np.ndarray, float]:
        """(every constraint met within the tolerances, eq, worst path constraint) of the pattern z."""
        traj = self.model.evaluate(z, with_gradient=False).nominal
        e, g = self.eq(traj), self.ineq(traj)
        return bool(np.all(np.abs(e) <= 1.0) and g.min() >= -self.limits.path_tol), e, float(g.min())


def _effort_residuals(traj: Trajectories, weights: Weights) -> np.ndarray:
    w = trapezoid_weights_s(traj.theta_deg.shape[-1])
    return np.concatenate([np.sqrt(weights.w_q * w) * traj.alpha_q, np.sqrt(weights.w_h * w) * traj.alpha_h], axis=-1)


def _penalty_residuals(eq14: _Eq14, weights: Weights, rho: float):
    """Eq. 13 plus rho times the squared Eq. 14 violations, as least-squares residuals."""
    def residuals_of(traj):
        return np.concatenate([_effort_residuals(traj, weights), np.sqrt(rho) * eq14.eq(traj),
                               np.sqrt(rho) * np.minimum(eq14.ineq(traj), 0.0)], axis=-1)
    return residuals_of


def _penalty_solve(cache: _Cached, residuals_of, max_batches: int, stages: list) -> Solve:
    """Gauss-Newton on a penalty merit over the on samples of an ``OnOff`` (``pulses.Solve``)."""
    def solve(onoff: OnOff, z_start: np.ndarray):
        z, res = least_squares_on(_least_squares, onoff, z_start, lambda z: residuals_of(cache(z).nominal),
                                  cache.jacobian(residuals_of), method="trf", ftol=1e-6, xtol=1e-6,
                                  max_nfev=max_batches)
        message = "no sample delivered" if res is None else str(res.message)
        stages.append(message)
        return z, res is None or res.status > 0, message
    return solve


def _sqp(cache: _Cached, eq14: _Eq14, weights: Weights, onoff: OnOff, z_start: np.ndarray, maxiter: int):
    """SLSQP on Eq. 13 under Eq. 14 over the on samples (bounded below by PW_min): (z, converged, result)."""
    eff_scale = 100.0  # Eq. 13 is ~1: scaled so SLSQP's objective tolerance is meaningful
    if onoff.n_on == 0:
        return onoff.full(np.zeros(0)), False, SimpleNamespace(message="no sample delivered", nit=0)

    def fun(z):
        ev = cache(z, onoff.on)
        f = eff_scale * float(effort_cost(ev.nominal, weights))
        return f, ev.gradient(f, eff_scale * effort_cost(ev.perturbed, weights))

    def con(c):
        jac = cache.jacobian(c)
        return dict(type="ineq", fun=onoff.restrict(lambda z: c(cache(z).nominal)),
                    jac=lambda sub: jac(onoff.full(sub), onoff.on))

    lb, ub = onoff.bounds()
    res = _minimize("SLSQP", onoff.restrict(fun), onoff.sub(z_start), jac=True, bounds=list(zip(lb, ub)),
                    constraints=[con(eq14.band), con(eq14.ineq)], options={"maxiter": maxiter, "ftol": 1e-6})
    x = np.asarray(res.x, float)
    finite = bool(np.all(np.isfinite(x)))
    z = onoff.full(np.clip(x, onoff.z_min, 1.0) if finite else x)
    return z, bool(res.success) and finite and eq14.check(z)[0], res


def strategy3(leg: LegParams, *, limits: Strategy3Limits = Strategy3Limits(), weights: Weights = WEIGHTINGS[1],
              penalties=(0.0, 10.0, 100.0, 1000.0), max_batches: int = 100, sqp_maxiter: int = 50,
              muscles=(QUADRICEPS, HAMSTRINGS)) -> SynthesisResult:
    """Sect. 2.2.2, third strategy: minimise Eq. 13 under every constraint of Eq. 14.

    From the paper's 10 % start SLSQP alone wanders (the final-state equality is far from linear
    there), so: (1) Gauss-Newton on Eq. 13 plus quadratic penalties of the Eq. 14 violations, with a
    rising penalty (0 first: Eq. 13 alone); (2) the delivered samples chosen (``pulses``) on the last
    penalty's merit; (3) SLSQP with the constraints proper over those samples, started there. The first
    of (3), (2) whose pattern meets Eq. 14 within the tolerances of ``limits`` is the result.
    ``muscles=(QUADRICEPS,)`` leaves the hamstrings unstimulated (what the least effort costs without them).
    """
    model = pattern_model(leg, N_SAMPLES, T_END_S / N_SAMPLES, muscles=muscles)
    cache, eq14, stages = _Cached(model), _Eq14(model, limits), []
    t0 = time.perf_counter()
    z = np.full(model.n_vars, INIT_FRACTION)
    for rho in penalties:
        z, relaxed_ok, _ = _penalty_solve(cache, _penalty_residuals(eq14, weights, rho), max_batches, stages)(
            OnOff.everything(model.n_vars), z)
    merit = _penalty_residuals(eq14, weights, penalties[-1])
    active = deliverable(model, z, _penalty_solve(cache, merit, max_batches, stages), merit,
                         jacobian=cache.jacobian(merit))
    onoff = OnOff(active.z > 0, threshold_z(model))
    z_sqp, sqp_ok, res = _sqp(cache, eq14, weights, onoff, active.z, sqp_maxiter)
    elapsed = time.perf_counter() - t0
    pen_ok = relaxed_ok and active.converged and eq14.check(active.z)[0]
    pw_q, pw_h, _ = _safe_samples(model, z_sqp if sqp_ok else active.z)
    z_written = np.concatenate([(pw_q, pw_h)[m] for m in muscles]) / model.pw_max_us  # Eq. 14 on the pattern as written
    ok, e, g_min = eq14.check(z_written)
    ok = ok and (sqp_ok or pen_ok)
    msg = (f"penalty {penalties[-1]:g}: {stages[len(penalties) - 1]}; on/off: {active.rounds} rounds, "
           f"{active.switches} switches; SLSQP: {res.message}")
    if not ok:
        msg += (f"; Eq. 14 violated (final error {e[0] * limits.final_angle_tol_deg:.3g} deg, "
                f"{e[1] * limits.final_velocity_tol_deg_s:.3g} deg/s, worst path {g_min:.3g})")
    cost = float(effort_cost(model.evaluate(z_written, with_gradient=False).nominal, weights))
    r = SynthesisResult("strategy3", leg.name, ok, msg, pw_q, pw_h, model.sample_s, int(res.nit),
                        cache.n_batches + active.n_batches, elapsed, cost, weighting=1)
    r.extra.update(limits=dict(limits.__dict__), result_from="SLSQP" if sqp_ok else "penalty Gauss-Newton",
                   **active.summary())
    return r


def reduced(leg: LegParams, *, amplitude_deg: float | None = None, sample_s: float = REDUCED_SAMPLE_S,
            weights: Weights = WEIGHTINGS[1], **kwargs) -> SynthesisResult:
    """Sect. 2.3: quadriceps only, Eq. 18, on SPEC 4's repetitive reference (3 cycles of 8 s)."""
    duration = criteria.REPETITIVE_CYCLES * criteria.REPETITIVE_CYCLE_S
    n = round(duration / sample_s)
    t = np.arange(round(duration / SAMPLE_DT_S) + 1) * SAMPLE_DT_S
    amp = criteria.repetitive_amplitude_deg(leg.name) if amplitude_deg is None else amplitude_deg
    return synthesize_tracking(leg, criteria.repetitive_reference(t, amp), n_samples=n, sample_s=sample_s,
                               weights=weights, muscles=(QUADRICEPS,), strategy="reduced", **kwargs)


def _strategy3(leg: LegParams, weighting: int = 1) -> SynthesisResult:
    """Strategy 3 has no tracking term: its weighting is fixed (the caller refuses another)."""
    return strategy3(leg)


def _reduced(leg: LegParams, weighting: int = 1) -> SynthesisResult:
    result = reduced(leg, weights=WEIGHTINGS[weighting])
    result.weighting = weighting
    return result


# the synthesis of each strategy by its name, as ``kneefes synthesize --strategy`` and the oracle choose it:
# name -> solve(leg, weighting) (scipy's METHODS table of solve_ivp, for strategies)
STRATEGIES = {"1": strategy1, "2": strategy2, "3": _strategy3, "reduced": _reduced,
              "strategy1": strategy1, "strategy2": strategy2, "strategy3": _strategy3}
WEIGHTED_STRATEGIES = ("1", "2", "reduced")  # those with a tracking term (Eq. 11's weights apply)


def replay(leg: LegParams, result: SynthesisResult, fatigue=None) -> SimResult:
    """Simulate the pattern as written (SPEC 5 grid) on a leg, with the project's simulator."""
    t, pw_q, pw_h = result.protocol()
    return simulate(leg, t, pw_q, pw_h, fatigue=fatigue)


def pattern_criteria(sim: SimResult, reference_deg: np.ndarray | None = None) -> dict:
    """Eqs. 15-17 (R_co as its time average and weighted by Tq + Th) and 19, and the final state, of a
    replayed pattern."""
    out = {
        "e_art_w": criteria.e_art(sim.t_s, sim.tq_nm, sim.th_nm, sim.dtheta_rad_s),
        "e_mus": criteria.e_mus(sim.t_s, sim.alpha_q, sim.alpha_h),
        "mean_r_co": criteria.mean_r_co(sim.t_s, sim.tq_nm, sim.th_nm),
        "torque_weighted_r_co": criteria.torque_weighted_r_co(sim.t_s, sim.tq_nm, sim.th_nm),
        "final_theta_deg": float(sim.theta_deg[-1]),
        "final_dtheta_deg_s": float(sim.dtheta_deg_s[-1]),
    }
    if reference_deg is not None:
        out["nrmsd_pct"] = criteria.nrmsd(sim.theta_deg, reference_deg)
        out["final_angle_error_deg"] = float(sim.theta_deg[-1] - reference_deg[-1])
    return out


def write_pattern(path, result: SynthesisResult, leg: LegParams, notes: str = "") -> None:
    """Write a successful pattern as a SPEC 5 protocol (atomically); refuse a failed solve."""
    if not result.success:
        raise SynthesisFailed(f"{result.strategy} for {result.subject} failed ({result.message}); nothing written")
    t, pw_q, pw_h = result.protocol()
    assert pw_q.min() >= 0 and pw_h.min() >= 0 and max(pw_q.max(), pw_h.max()) <= leg.pw_max_us
    below = [pw for pw in np.concatenate([pw_q, pw_h]) if 0.0 < pw < leg.pw_min_us]
    if below:  # the optimisation decides on/off (pulses.py): reaching here is a bug, never a file
        raise SynthesisFailed(f"{result.strategy} for {result.subject}: PW {min(below):g} us is below the leg's "
                              f"threshold PW_min = {leg.pw_min_us:g} us; nothing written")
    meta = {"subject": leg.name, "frequency_hz": f"{leg.frequency_hz:g}", "fcm": leg.fcm, "fatigue": "off",
            "notes": notes or f"fes_gym.synthesis {result.strategy}", "strategy": result.strategy}
    if leg.muscle_model is not None:  # planned for another muscle model than the subject's file may hold
        meta["muscle_model"] = muscle_model_of(leg).name
    if result.weighting is not None:
        meta["weighting"] = str(result.weighting)
    write_protocol(path, t, pw_q, pw_h, metadata=meta)
