"""A stimulation pattern as an optimisation variable: rollouts and batched forward differences.

The pattern is ``n_samples`` PW samples per stimulated muscle, each held for ``sample_s`` (a whole
number of pulses). Variables are z = PW / PW_max in [0, 1], quadriceps samples first. Costs and
constraints are evaluated on the 0.01 s sample grid and are vectorised over rollouts, so one batch of
perturbed rollouts gives every gradient and constraint Jacobian of an iterate.

``PatternModel`` rolls out the paper's Huxley muscle in one compiled batch (``_kernels``); a leg whose muscles follow
another model (``fes_gym.model.muscles``: Ding's) is rolled out by ``SeamPatternModel`` through that model's own
kernel. ``pattern_model`` picks the one a leg needs; ``QuadricepsForce`` is where either holds the quadriceps' force
scale, which the MPC re-estimates.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fes_gym.errors import InputError
from fes_gym.grid import MAX_SUBSTEP_S, NS_PER_S, Grid, make_grid
from fes_gym.kernels import N_REC
from fes_gym.model import LegParams
from fes_gym.model.layout import N_STATE, OMEGA, THETA
from fes_gym.model.muscles import HUXLEY, CompiledMuscleModel, muscle_model_of
from fes_gym.model.params import PW_SAFETY_LIMIT_US
from fes_gym.simulator import (
    GRID_CACHE_SIZE,
    SimState,
    Stepper,
    fatigue_params,
    grid_step_s,
    initial_state,
    model_fatigue_on,
)
from fes_gym.synthesis._kernels import perturbed_rollouts, rollout_checkpoints

SAMPLE_DT_S = 0.01  # grid of the cost integrals (and of SPEC 5 files)
FD_STEP = 1e-2  # SPEC 4: forward-difference step on PW / PW_max that converges (the default 1.5e-8 stalls)
QUADRICEPS, HAMSTRINGS = 0, 1
# A PW below the stimulator's resolution is not delivered (plausible value). Without it the optimiser
# exploits the model's jump at PW = 0+ (alpha = c1 / (1 + exp(c2 c3)) ~ 0.018 for any positive PW).
PW_RESOLUTION_US = 1.0


@dataclass
class Trajectories:
    """Rollouts on the sample grid; arrays shaped (..., n_rows): one row per rollout."""

    t_s: np.ndarray
    theta_deg: np.ndarray
    dtheta_deg_s: np.ndarray
    alpha_q: np.ndarray
    alpha_h: np.ndarray

    @classmethod
    def from_rec(cls, t_s: np.ndarray, rec: np.ndarray) -> "Trajectories":
        """Copies, not views: the models reuse their record buffers, and an evaluation may be kept."""
        return cls(t_s, np.degrees(rec[..., THETA]), np.degrees(rec[..., OMEGA]),
                   np.array(rec[..., N_STATE]), np.array(rec[..., N_STATE + 1]))


@dataclass
class Evaluation:
    """The nominal rollout of z and, if asked, one forward-difference rollout per variable of ``columns``.

    ``dz[b]`` is the signed step of the b-th of them (backward at the upper bound, so PW never exceeds
    PW_max); ``columns`` is a mask over the variables (None: every one), and the gradient and Jacobian have
    one column per variable it holds. ``start`` is what the model restarts the perturbed rollouts from.
    """

    z: np.ndarray
    nominal: Trajectories
    perturbed: Trajectories | None = None
    dz: np.ndarray | None = None
    columns: np.ndarray | None = None
    start: tuple = ()

    def gradient(self, f_nominal: float, f_perturbed: np.ndarray) -> np.ndarray:
        return (np.asarray(f_perturbed) - f_nominal) / self.dz

    def jacobian(self, c_nominal: np.ndarray, c_perturbed: np.ndarray) -> np.ndarray:
        """(n_constraints, n_vars) from constraint vectors c(nominal) (m,) and c(perturbed) (n_vars, m)."""
        return ((np.asarray(c_perturbed) - c_nominal[None, :]) / self.dz[:, None]).T


@dataclass(frozen=True)
class QuadricepsForce:
    """Where a leg's kernel vector and state hold its quadriceps' force scale (its muscle model's ``force_key``), and
    their values at the leg's own: Huxley's Fcm and Kcm (Kcm is proportional, SPEC 3) and no state (its fitness mu is
    a fraction); Ding's A_rest and A. ``of`` finds them by halving the force key, so that a factor on the force
    (what fatigue or another day does to it) is one code path for every model behind the seam."""

    p_slots: np.ndarray
    p_base: np.ndarray
    x_slots: np.ndarray
    x_base: np.ndarray

    @classmethod
    def of(cls, leg: LegParams) -> "QuadricepsForce":
        muscle = muscle_model_of(leg)
        force = muscle.muscle_values(leg, "quadriceps")[muscle.force_key]
        base = Stepper(leg)
        halved = Stepper(muscle.with_muscle_values(leg, "quadriceps", {muscle.force_key: 0.5 * force}))
        p_slots = np.flatnonzero(halved.p != base.p)
        x_slots = np.flatnonzero(halved.state.x != base.state.x)
        # halving is exact in floating point: a slot that moved otherwise is no force scale a factor multiplies
        if not (np.array_equal(halved.p[p_slots], 0.5 * base.p[p_slots])
                and np.array_equal(halved.state.x[x_slots], 0.5 * base.state.x[x_slots])):
            raise ValueError(f"the {muscle.name} model's {muscle.force_key} moves its kernel vector or state out of "
                             "proportion: no factor on the quadriceps' force scales it")
        return cls(p_slots, base.p[p_slots], x_slots, base.state.x[x_slots])

    def scale_params(self, p: np.ndarray, scale: float) -> None:
        """The kernel vector p's force scale at ``scale`` times the leg's."""
        p[self.p_slots] = scale * self.p_base

    def scale_state(self, x: np.ndarray, scale: float) -> None:
        """The state x's force scale (Ding's A) at ``scale`` times the leg's at rest: a model without fatigue, as the
        MPC plans with, keeps it there."""
        x[self.x_slots] = scale * self.x_base


class PatternModel:
    """A leg model, a horizon of ``n_samples`` samples of ``sample_s`` per muscle, and a start state.

    ``muscles``: the stimulated muscles (QUADRICEPS, HAMSTRINGS); the others get PW 0 (not delivered).
    ``fcm_scale`` multiplies the quadriceps' force scale (``QuadricepsForce``: Fcm and Kcm for Huxley, what fatigue
    does, SPEC 2; A_rest and A for Ding) in the kernel vector and the start state, for online use.
    Pulses fall at k/f on the start state's clock; a sample's PW holds for the pulses within it.
    The Huxley muscle only: a leg of another muscle model raises ValueError (``pattern_model`` gives its model).
    """

    def __init__(self, leg: LegParams, n_samples: int, sample_s: float, *, muscles=(QUADRICEPS, HAMSTRINGS),
                 fatigue=None, state: SimState | None = None, fcm_scale: float = 1.0):
        if type(self) is PatternModel and leg.muscle_model is not None:
            raise ValueError(f"PatternModel rolls out the Huxley muscle (fes_gym.kernels); leg {leg.name}'s muscles "
                             f"follow the {muscle_model_of(leg).name} model: use "
                             "fes_gym.synthesis.problem.pattern_model(leg, ...)")
        if not leg.pw_max_us <= PW_SAFETY_LIMIT_US:  # a leg may hold a recording's limit (up to 1000 us)
            raise InputError(f"leg {leg.name}: pw_max_us = {leg.pw_max_us:g} us: a synthesised pattern is delivered, "
                             f"so its PW stays within {PW_SAFETY_LIMIT_US:g} us (SPEC 1)")
        self.leg = leg
        self.n_samples = int(n_samples)
        self.sample_s = float(sample_s)
        self.muscles = tuple(muscles)
        self.pw_max_us = leg.pw_max_us
        self.seg_rows = round(sample_s / SAMPLE_DT_S)
        if self.seg_rows < 1 or abs(self.seg_rows * SAMPLE_DT_S - sample_s) > 1e-9:
            raise ValueError(f"sample length {sample_s:g} s must be a whole number of {SAMPLE_DT_S} s")
        self.n_rows = self.n_samples * self.seg_rows + 1
        self.t_s = np.arange(self.n_rows) * SAMPLE_DT_S
        self._seg_row = np.arange(self.n_samples + 1, dtype=np.int64) * self.seg_rows
        self.p = self._params(fatigue)
        self._grids: dict[int, tuple] = {}
        self.quadriceps_force = QuadricepsForce.of(leg)
        self.fcm_scale = float(fcm_scale)  # set_state scales the start state's force with it
        self.set_state(initial_state(leg) if state is None else state)
        self.set_fcm_scale(fcm_scale)
        n_m = len(self.muscles)
        self.n_vars = n_m * self.n_samples
        self._var_muscle = np.repeat(np.asarray(self.muscles, np.int64), self.n_samples)
        self._var_seg = np.tile(np.arange(self.n_samples, dtype=np.int64), n_m)
        self._alloc(N_STATE, N_REC)

    def _params(self, fatigue) -> np.ndarray:
        return self.leg.to_array(fatigue_params(fatigue))

    def _alloc(self, n_state: int, n_rec: int) -> None:
        self._rec = np.empty((self.n_rows, n_rec))
        self._cx = np.empty((self.n_samples, n_state))
        self._csince = np.empty((self.n_samples, 2))
        self._calpha = np.empty((self.n_samples, 2))
        self._out = np.empty((self.n_vars, self.n_rows, n_rec))

    @property
    def duration_s(self) -> float:
        return self.n_samples * self.sample_s

    def set_state(self, state: SimState) -> None:
        """Start from a simulator state (any time: the grid follows the pulse train's phase there), its quadriceps'
        force at ``fcm_scale``."""
        self.x0 = state.x.copy()
        self.quadriceps_force.scale_state(self.x0, self.fcm_scale)
        self.since0 = state.since_s.copy()
        self.alpha0 = state.alpha.copy()
        self.grid, self._seg_step, self._seg_pulse, self._pulse_seg, self.alpha_rows = self._grid_at(state.t_ns)

    def _grid_at(self, t_ns: int) -> tuple:
        """The horizon's grid from t_ns, with each segment's first step and pulse, each pulse's segment and
        ``alpha_rows``; the same for every start at the same phase of the pulse period (MPC re-plans there)."""
        period_ns = NS_PER_S / self.leg.frequency_hz
        key = t_ns % round(period_ns) if abs(period_ns - round(period_ns)) < 1e-6 else t_ns
        if key not in self._grids:
            if len(self._grids) >= GRID_CACHE_SIZE:
                self._grids.clear()
            grid = self._make_grid(t_ns)
            seg_ns = grid.sample_ns[:: self.seg_rows]
            pulse_seg = np.searchsorted(seg_ns, grid.pulse_ns, side="right") - 1
            self._grids[key] = (grid, grid.sample_step[:: self.seg_rows].copy(), np.searchsorted(grid.pulse_ns, seg_ns),
                                pulse_seg, _alpha_rows(grid, pulse_seg))
        return self._grids[key]

    def _make_grid(self, t_ns: int) -> Grid:
        return make_grid(self.leg, self.t_s, t0_ns=t_ns)

    def set_fcm_scale(self, scale: float) -> None:
        self.fcm_scale = float(scale)
        self.quadriceps_force.scale_params(self.p, scale)
        self.quadriceps_force.scale_state(self.x0, scale)

    def samples_us(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """PW per sample (us) of each muscle, clipped to [0, PW_max]; below PW_RESOLUTION_US it is 0."""
        pw = np.clip(np.asarray(z, float), 0.0, 1.0).reshape(len(self.muscles), self.n_samples) * self.pw_max_us
        pw[pw < PW_RESOLUTION_US] = 0.0
        out = [np.zeros(self.n_samples), np.zeros(self.n_samples)]
        for k, m in enumerate(self.muscles):
            out[m] = pw[k]
        return out[0], out[1]

    def _pulses(self, z):
        pw_q, pw_h = self.samples_us(z)
        return pw_q[self._pulse_seg], pw_h[self._pulse_seg]

    def evaluate(self, z: np.ndarray, *, with_gradient: bool = True, fd_step: float = FD_STEP,
                 dz: np.ndarray | None = None, columns: np.ndarray | None = None) -> Evaluation:
        """The rollout of z and, with_gradient, one per variable b moved by dz[b] (default: the forward
        difference step, backward at PW_max); a dz of -z[b] switches that sample off. ``columns``: a mask of
        the variables moved (default: every one), as in ``perturb``."""
        ev = self._nominal(np.clip(np.asarray(z, float), 0.0, 1.0))
        if with_gradient:
            self.perturb(ev, fd_step=fd_step, dz=dz, columns=columns)
        return ev

    def _nominal(self, z: np.ndarray) -> Evaluation:
        pq, ph = self._pulses(z)
        g = self.grid
        rollout_checkpoints(self.x0, self.since0, self.alpha0, pq, ph, g.t_s, g.h_s, g.pulse_t_s, self.p, g.rec_at,
                            self._seg_step, self._rec, self._cx, self._csince, self._calpha)
        return Evaluation(z, Trajectories.from_rec(self.t_s, self._rec),
                          start=(pq, ph, self._cx.copy(), self._csince.copy(), self._calpha.copy(), self._rec.copy()))

    def _steps(self, ev: Evaluation, fd_step: float, dz: np.ndarray | None,
               columns: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(mask of the variables moved, their steps dz)."""
        cols = np.ones(self.n_vars, bool) if columns is None else np.asarray(columns, bool)
        if dz is None:
            dz = np.where(ev.z + fd_step <= 1.0, fd_step, -fd_step)
        return cols, np.asarray(dz, float)[cols]

    def perturb(self, ev: Evaluation, *, fd_step: float = FD_STEP, dz: np.ndarray | None = None,
                columns: np.ndarray | None = None) -> Evaluation:
        """Add to ``ev`` (this model's nominal rollout) one rollout per variable of the mask ``columns`` (default:
        every one), moved by its dz (``evaluate``'s): a Jacobian in the delivered samples costs their rollouts only."""
        cols, dz = self._steps(ev, fd_step, dz, columns)
        pq, ph, cx, csince, calpha, rec = ev.start
        g, out = self.grid, self._out[: dz.size]
        perturbed_rollouts(cx, csince, calpha, pq, ph, self._var_muscle[cols], self._var_seg[cols], dz * self.pw_max_us,
                           g.t_s, g.h_s, g.pulse_t_s, self.p, g.rec_at, self._seg_step, self._seg_pulse, self._seg_row,
                           rec, out)
        ev.perturbed, ev.dz, ev.columns = Trajectories.from_rec(self.t_s, out), dz, cols
        return ev


class SeamPatternModel(PatternModel):
    """``PatternModel`` for a leg whose muscles follow another compiled model than Huxley's
    (``fes_gym.model.muscles``, e.g. Ding's): the same pattern, variables, sample grid and ``Evaluation``, the model's
    own state, parameters and integration step (``simulate``'s fast path: its grid is ``simulate``'s). A rollout is
    ``CompiledMuscleModel.run``: the nominal one segment by segment (each segment's start state checkpointed),
    each forward difference from its segment's checkpoint, one call per variable (not one compiled batch as for
    Huxley: some times slower). No electromechanical delay, as ``PatternModel``."""

    def __init__(self, leg: LegParams, n_samples: int, sample_s: float, **kwargs):
        self.muscle = muscle_model_of(leg)
        if not isinstance(self.muscle, CompiledMuscleModel):
            raise ValueError(f"SeamPatternModel rolls out a compiled muscle model other than Huxley's; leg "
                             f"{leg.name}'s muscles follow the {self.muscle.name} model: use PatternModel")
        self._stretch_cache: dict[int, tuple] = {}
        super().__init__(leg, n_samples, sample_s, **kwargs)

    def _params(self, fatigue) -> np.ndarray:
        return self.muscle.params_array(self.leg, model_fatigue_on(self.muscle, fatigue))

    def _alloc(self, n_state: int, n_rec: int) -> None:
        super()._alloc(self.muscle.n_state, self.muscle.n_rec)

    def _make_grid(self, t_ns: int) -> Grid:
        return make_grid(self.leg, self.t_s, t0_ns=t_ns, max_substep_s=grid_step_s(self.muscle, self.leg,
                                                                                   MAX_SUBSTEP_S))

    def set_state(self, state: SimState) -> None:
        super().set_state(state)
        key = id(self.grid)
        if key not in self._stretch_cache or self._stretch_cache[key][0] is not self.grid:
            if len(self._stretch_cache) >= GRID_CACHE_SIZE:
                self._stretch_cache.clear()
            self._stretch_cache[key] = (self.grid, self._stretches())
        self._nominal_runs, self._restart_runs = self._stretch_cache[key][1]

    def _stretches(self) -> tuple[list, list]:
        """Each segment's stretch of the horizon's grid, and the stretch from each segment's start to the end:
        (sub-grid, first row, first pulse, the segment's end pulse)."""
        g, last_row = self.grid, self.n_rows - 1
        nominal, restart = [], []
        for s in range(self.n_samples):
            i0, i1 = int(self._seg_step[s]), int(self._seg_step[s + 1])
            r0, r1 = int(self._seg_row[s]), int(self._seg_row[s + 1])
            p0, p1 = int(self._seg_pulse[s]), int(self._seg_pulse[s + 1])
            nominal.append((_stretch(g, i0, i1, r0, r1, p0, p1), r0, p0, p1))
            restart.append((_stretch(g, i0, g.n_steps, r0, last_row, p0, g.n_pulses), r0, p0, p1))
        return nominal, restart

    def _trajectories(self, rec: np.ndarray) -> Trajectories:
        f = self.muscle.trajectory(rec, self.p)
        return Trajectories(self.t_s, f["theta_deg"], f["dtheta_deg_s"], f["alpha_q"], f["alpha_h"])

    def _run(self, x, since, alpha, grid: Grid, pq, ph) -> np.ndarray:
        return self.muscle.run(x, since, alpha, grid, pq, ph, self.p, "fast", 0.0, 0.0)

    def _nominal(self, z: np.ndarray) -> Evaluation:
        """``PatternModel._nominal``, rolled out by the leg's muscle model."""
        pq, ph = self._pulses(z)
        x, since, alpha = self.x0.copy(), self.since0.copy(), self.alpha0.copy()
        for s, (grid, r0, p0, p1) in enumerate(self._nominal_runs):
            self._cx[s], self._csince[s], self._calpha[s] = x, since, alpha
            # a segment's last row (its state before the next segment's pulses) is the next segment's first
            self._rec[r0:r0 + grid.sample_ns.size] = self._run(x, since, alpha, grid, pq[p0:p1], ph[p0:p1])
        return Evaluation(z, self._trajectories(self._rec),
                          start=(pq, ph, self._cx.copy(), self._csince.copy(), self._calpha.copy(), self._rec.copy()))

    def perturb(self, ev: Evaluation, *, fd_step: float = FD_STEP, dz: np.ndarray | None = None,
                columns: np.ndarray | None = None) -> Evaluation:
        """``PatternModel.perturb``, one call of the leg's muscle model per variable."""
        cols, dz = self._steps(ev, fd_step, dz, columns)
        pq, ph, cx, csince, calpha, rec = ev.start
        delta_us = dz * self.pw_max_us
        out = self._out[: dz.size]
        for k, b in enumerate(np.flatnonzero(cols)):
            s = self._var_seg[b]
            grid, r0, p0, p1 = self._restart_runs[s]
            q, h = pq[p0:].copy(), ph[p0:].copy()
            (q if self._var_muscle[b] == QUADRICEPS else h)[:p1 - p0] += delta_us[k]
            out[k, :r0] = rec[:r0]
            out[k, r0:] = self._run(cx[s].copy(), csince[s].copy(), calpha[s].copy(), grid, q, h)
        ev.perturbed, ev.dz, ev.columns = self._trajectories(out), dz, cols
        return ev


def _alpha_rows(g: Grid, pulse_seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, weights in s) with sum(weights * alpha[rows] ** 2) the trapezoid integral of alpha ** 2 on the
    sample grid, in one row per sample instead of one per 0.01 s. The recruitment in force (both models) is
    that of the last pulse delivered at or before a row, and every pulse of a sample has that sample's PW: the
    rows from a sample's first pulse to the next sample's first hold one value for any z (rows before the first
    pulse hold the start's). So each such run of rows is its first row with their weights summed."""
    last = np.searchsorted(g.pulse_ns, g.sample_ns, side="right") - 1
    holder = np.where(last >= 0, pulse_seg[np.maximum(last, 0)], -1)
    first = np.flatnonzero(np.r_[True, holder[1:] != holder[:-1]])
    return first, np.add.reduceat(trapezoid_weights_s(g.sample_ns.size), first)


def _stretch(g: Grid, i0: int, i1: int, r0: int, r1: int, p0: int, p1: int) -> Grid:
    """Steps i0 .. i1 - 1 of grid g (samples r0 .. r1, pulses p0 .. p1 - 1) as a grid of their own."""
    t0_s, s0_ns = g.t_s[i0], g.sample_ns[r0]
    rec_at = g.rec_at[i0:i1 + 1]
    return replace(g, t0_ns=g.t0_ns + int(s0_ns), t_s=g.t_s[i0:i1 + 1] - t0_s, h_s=g.h_s[i0:i1],
                   sample_ns=g.sample_ns[r0:r1 + 1] - s0_ns, sample_step=g.sample_step[r0:r1 + 1] - i0,
                   rec_at=np.where(rec_at >= 0, rec_at - r0, -1), pulse_ns=g.pulse_ns[p0:p1] - s0_ns,
                   pulse_t_s=g.pulse_t_s[p0:p1] - t0_s, first_pulse=g.first_pulse + p0)


def pattern_model(leg: LegParams, n_samples: int, sample_s: float, **kwargs) -> PatternModel:
    """The pattern model a leg's muscles need: ``PatternModel`` (Huxley's compiled batch) or ``SeamPatternModel``."""
    cls = PatternModel if muscle_model_of(leg) is HUXLEY else SeamPatternModel
    return cls(leg, n_samples, sample_s, **kwargs)


def trapezoid_weights_s(n_rows: int, dt_s: float = SAMPLE_DT_S) -> np.ndarray:
    """Weights w with sum(w * f) = trapezoidal integral of f over the grid (s)."""
    w = np.full(n_rows, dt_s)
    w[0] = w[-1] = 0.5 * dt_s
    return w


def protocol_from_samples(pw_q_us: np.ndarray, pw_h_us: np.ndarray, sample_s: float,
                          dt_s: float = SAMPLE_DT_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SPEC 5 grid (t, PW in force) of a sampled pattern, through its end time."""
    n = len(pw_q_us)
    n_rows = round(n * sample_s / dt_s) + 1
    t = np.arange(n_rows) * dt_s
    idx = np.minimum(np.floor(t / sample_s + 1e-9).astype(int), n - 1)
    return t, np.asarray(pw_q_us, float)[idx], np.asarray(pw_h_us, float)[idx]
