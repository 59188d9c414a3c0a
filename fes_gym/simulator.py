"""The knee-FES simulator: a fast compiled path, a SciPy reference path, a step API and a batch API.

Pulses are delivered at ``k/f`` on the simulation clock, which starts at the initial state (a
protocol's first sample); pulse k uses the PW in force at that instant, i.e. the last sample at or
before it (SPEC 1-2). Every path integrates on the grid of ``fes_gym.grid.make_grid``. The command line
is ``python -m fes_gym.simulate`` (``fes_gym/simulate.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.integrate import solve_ivp

from fes_gym.grid import MAX_SUBSTEP_S, NS_PER_S, Grid, make_grid
from fes_gym.kernels import N_REC, REC_ALL, rk4_batch, rk4_hold, rk4_run
from fes_gym.model import PW_RECORDED_LIMIT_US, FatigueParams, LegParams
from fes_gym.model.equations import calcium_phase, derivatives, recruitment, rest_strain
from fes_gym.model.layout import (
    ARM,
    EPSC_H,
    EPSC_Q,
    FC_H,
    FC_Q,
    HAM,
    KC_H,
    KC_Q,
    MU_H,
    MU_Q,
    N_STATE,
    OMEGA,
    QUAD,
    TAU_C,
    TAU_R,
    THETA,
)
from fes_gym.model.limits import KNEE_ANGLE_RANGE_DEG
from fes_gym.model.muscles import HUXLEY, CompiledMuscleModel, MuscleModel, muscle_model_of

GRID_CACHE_SIZE = 4096  # control-interval grids a Stepper keeps (one per phase in the pulse period)


def fatigue_params(fatigue: bool | FatigueParams | None) -> FatigueParams | None:
    """SPEC 2's fatigue as the simulator's ``fatigue`` argument gives it: True, its defaults; False or None, none."""
    if fatigue is True:
        return FatigueParams()
    if fatigue is False or fatigue is None:
        return None
    if isinstance(fatigue, FatigueParams):
        return fatigue
    raise TypeError(f"fatigue must be a bool or FatigueParams, got {fatigue!r}")


@dataclass
class SimState:
    """Everything needed to continue a simulation: the ODE state and where the pulse train stands.

    ``x`` is [theta (rad), theta' (rad/s), Kc_q, Fc_q, eps_c_q, Kc_h, Fc_h, eps_c_h, mu_q, mu_h];
    ``since_s`` is the time since each muscle's last delivered pulse (-1: none yet); ``alpha`` is the
    recruitment in force; ``t_ns`` is the simulation clock (ns since the initial state), on which
    pulses fall at k/f.
    """

    x: np.ndarray
    since_s: np.ndarray
    alpha: np.ndarray
    t_ns: int = 0

    @property
    def t_s(self) -> float:
        return self.t_ns / NS_PER_S

    @property
    def theta_deg(self) -> float:
        return math.degrees(self.x[THETA])

    def copy(self) -> "SimState":
        return replace(self, x=self.x.copy(), since_s=self.since_s.copy(), alpha=self.alpha.copy())


def initial_state(leg: LegParams, theta_deg: float | None = None) -> SimState:
    """SPEC 2's initial state: at rest (theta0 unless given), still, no force, fitness 1 (or the leg's muscle
    model's state at rest: ``fes_gym.model.muscles``)."""
    theta = leg.theta0_rad if theta_deg is None else math.radians(theta_deg)
    model = muscle_model_of(leg)
    if model is not HUXLEY:
        return SimState(model.initial_x(leg, theta), np.array([-1.0, -1.0]), np.zeros(2), 0)
    p = leg.to_array()
    x = np.zeros(N_STATE)
    x[THETA] = theta
    x[EPSC_Q] = rest_strain(theta, p, QUAD)
    x[EPSC_H] = rest_strain(theta, p, HAM)
    x[MU_Q] = x[MU_H] = 1.0
    return SimState(x, np.array([-1.0, -1.0]), np.zeros(2), 0)


@dataclass
class BatchResult:
    """Rollouts on a common time grid in SPEC units (angles in degrees): arrays shaped (samples,) for one
    simulation, (batch, samples) for ``simulate_batch``. Forces Fc (N), torques Fc r (N m), recruitment
    alpha and fitness mu per muscle."""

    t_s: np.ndarray
    theta_deg: np.ndarray
    dtheta_deg_s: np.ndarray
    fq_n: np.ndarray
    fh_n: np.ndarray
    tq_nm: np.ndarray
    th_nm: np.ndarray
    alpha_q: np.ndarray
    alpha_h: np.ndarray
    mu_q: np.ndarray
    mu_h: np.ndarray

    @property
    def theta_rad(self) -> np.ndarray:
        return np.radians(self.theta_deg)

    @property
    def dtheta_rad_s(self) -> np.ndarray:
        return np.radians(self.dtheta_deg_s)


@dataclass
class SimResult(BatchResult):
    """One simulated trajectory, sampled at ``t_s``: ``BatchResult``'s fields, the contractile states, the
    PW per sample and the state to continue from."""

    kc_q: np.ndarray = None  # type: ignore[assignment]
    kc_h: np.ndarray = None  # type: ignore[assignment]
    epsc_q: np.ndarray = None  # type: ignore[assignment]
    epsc_h: np.ndarray = None  # type: ignore[assignment]
    pw_q_us: np.ndarray = None  # type: ignore[assignment]
    pw_h_us: np.ndarray = None  # type: ignore[assignment]
    final_state: SimState = None  # type: ignore[assignment]
    method: str = "fast"
    subject: str = ""
    recorded_pw: bool = False  # PW taken as recorded (may exceed the 420 us safety limit, SPEC 1)
    extra: dict = field(default_factory=dict)
    muscle_model: str = "huxley"  # the muscles' model (``fes_gym.model.muscles``); kc_* and epsc_* are Huxley's
    muscle_states: dict = field(default_factory=dict)  # another model's states by name (e.g. Ding's "a_n_per_s_q")


def _trajectory(t_s, rec: np.ndarray, r_q, r_h) -> dict[str, np.ndarray]:
    """``BatchResult``'s fields from recorded rows (..., N_REC): the state, then alpha_q, alpha_h."""
    return {"t_s": t_s, "theta_deg": np.degrees(rec[..., THETA]), "dtheta_deg_s": np.degrees(rec[..., OMEGA]),
            "fq_n": rec[..., FC_Q], "fh_n": rec[..., FC_H], "tq_nm": rec[..., FC_Q] * r_q,
            "th_nm": rec[..., FC_H] * r_h, "alpha_q": rec[..., N_STATE], "alpha_h": rec[..., N_STATE + 1],
            "mu_q": rec[..., MU_Q], "mu_h": rec[..., MU_H]}


def _result(leg: LegParams, t_s, rec, pw_q, pw_h, final: SimState, method: str) -> SimResult:
    # contiguous copies of the recorded columns (small arrays the heap reuses, where one more copy of the
    # whole record would be fresh memory on every call)
    fields = {k: np.ascontiguousarray(v) for k, v in
              _trajectory(t_s, rec, leg.quadriceps.moment_arm_m, leg.hamstrings.moment_arm_m).items()}
    return SimResult(**fields, kc_q=rec[:, KC_Q].copy(), kc_h=rec[:, KC_H].copy(), epsc_q=rec[:, EPSC_Q].copy(),
                     epsc_h=rec[:, EPSC_H].copy(), pw_q_us=np.asarray(pw_q, float), pw_h_us=np.asarray(pw_h, float),
                     final_state=final, method=method, subject=leg.name)


def check_pw(pw_us: np.ndarray, leg: LegParams, what: str = "PW", *, recorded_pw: bool = False) -> np.ndarray:
    """Refuse NaN, negative or above-PW_max pulse widths (SPEC 1 safety limit); a recording's PW
    (``recorded_pw``) may reach 1000 us."""
    pw = np.asarray(pw_us, dtype=float)
    limit_us, label = (PW_RECORDED_LIMIT_US, "the recording limit") if recorded_pw else (leg.pw_max_us, "PW_max")
    if not np.all(np.isfinite(pw)):
        raise ValueError(f"{what} contains NaN or infinite values")
    if pw.size and pw.min() < 0.0:
        raise ValueError(f"{what} contains a negative pulse width ({pw.min():g} us)")
    if pw.size and pw.max() > limit_us:
        raise ValueError(f"{what} {pw.max():.10g} us exceeds {label} = {limit_us:g} us")
    return pw


FORCE_PHYSICAL_N = 2e4  # no muscle force of this model reaches it (Fcm <= 5000 N)


def check_physical(res: SimResult, what: str) -> None:
    """Refuse a result outside physical ranges (non-finite, angles far beyond a knee's, forces beyond any
    muscle's): a model or parameter error, never a result to write."""
    lo, hi = KNEE_ANGLE_RANGE_DEG
    columns = (("knee angle", res.theta_deg, lo, hi, "deg"), ("quadriceps force", res.fq_n, -FORCE_PHYSICAL_N,
               FORCE_PHYSICAL_N, "N"), ("hamstrings force", res.fh_n, -FORCE_PHYSICAL_N, FORCE_PHYSICAL_N, "N"))
    for name, values, low, high, unit in columns:
        bad = np.flatnonzero(~((values >= low) & (values <= high)))
        if bad.size:
            i = bad[0]
            raise ValueError(f"{what}: simulated {name} {values[i]:.6g} {unit} at t = {res.t_s[i]:.12g} s is outside "
                             f"the physical range [{low:g}, {high:g}] {unit}: check the leg's parameters")


def pw_above_limit_us(leg: LegParams, pw_q_us: np.ndarray, pw_h_us: np.ndarray) -> float | None:
    """A recording's largest PW when it exceeds the leg's PW_max (to be taken as recorded, SPEC §1), else None."""
    top_us = float(max(np.max(pw_q_us, initial=0.0), np.max(pw_h_us, initial=0.0)))
    return top_us if top_us > leg.pw_max_us else None


def simulate(
    leg: LegParams,
    t_s,
    pw_q_us,
    pw_h_us=None,
    *,
    fatigue: bool | FatigueParams | None = None,
    method: str = "fast",
    state: SimState | None = None,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    recorded_pw: bool = False,
    max_substep_s: float = MAX_SUBSTEP_S,
    currents_ma: dict | None = None,
) -> SimResult:
    """Simulate a protocol sampled at times ``t_s`` (strictly increasing) with the PW in force at each sample.

    method: "fast" (compiled RK4 on the pulse-aligned grid, steps <= ``max_substep_s``) or "reference"
    (``solve_ivp`` LSODA, piecewise between Pi_c breakpoints, on the same pulse schedule). ``state``
    continues from a previous ``final_state`` (t_s[0] is then its time). ``recorded_pw=True`` takes a
    recording's PW as recorded, up to 1000 us (SPEC 1), beyond the leg's safety limit; the result says
    so (``SimResult.recorded_pw``).

    What a leg file adds to the paper's model (SPEC 3) applies here: ``currents_ma`` (muscle -> the stimulation
    current in mA, one value or one per sample; None: the curve's own) moves Eq. 3's curve by the charge per
    pulse (``MuscleParams.charge_factor``); each muscle's ``delay_s`` delays its response (``delayed_commands``:
    only from rest, ``state`` None); ``theta_deg`` is the angle as the leg's sensor reads it (plus
    ``sensor_offset_deg``; the state and the other columns are the knee's own).
    """
    st = initial_state(leg) if state is None else state.copy()
    t = np.asarray(t_s, dtype=float)
    muscles = muscle_model_of(leg)
    grid = make_grid(leg, t, t0_ns=st.t_ns, max_substep_s=grid_step_s(muscles, leg, max_substep_s))
    pw_q = check_pw(pw_q_us, leg, "quadriceps PW", recorded_pw=recorded_pw)
    pw_h = check_pw(np.zeros_like(t) if pw_h_us is None else pw_h_us, leg, "hamstrings PW", recorded_pw=recorded_pw)
    if pw_q.shape != t.shape or pw_h.shape != t.shape:
        raise ValueError("PW arrays must have one value per sample time")
    model_leg, drive_q, drive_h = at_currents(leg, pw_q, pw_h, currents_ma)
    drive_q, drive_h, shared_delay_s = delayed_commands(model_leg, t, drive_q, drive_h)
    if shared_delay_s > 0.0 and state is not None:
        raise ValueError(f"leg {leg.name}: an electromechanical delay is simulated from rest only (state=None)")
    cq, ch = grid.pulse_commands(drive_q, drive_h)
    if method not in ("fast", "reference"):
        raise ValueError(f"method must be 'fast' or 'reference', got {method!r}")
    if muscles is not HUXLEY:
        res = _compiled_run(muscles, model_leg, st, grid, t, cq, ch, fatigue, method, rtol, atol, shared_delay_s)
        res.pw_q_us, res.pw_h_us = pw_q, pw_h
    else:
        res = _huxley_run(model_leg, st, grid, t, cq, ch, fatigue, method, rtol, atol, shared_delay_s, pw_q, pw_h)
    res.subject = leg.name
    if leg.sensor_offset_deg != 0.0:
        res.theta_deg = res.theta_deg + leg.sensor_offset_deg
    res.recorded_pw = recorded_pw
    return res


def grid_step_s(muscles, leg: LegParams, max_substep_s: float) -> float:
    """The grid's longest step: the caller's, and no longer than another muscle model needs."""
    return max_substep_s if muscles is HUXLEY else min(max_substep_s, muscles.max_step_s(leg))


def _delayed(rec: np.ndarray, t: np.ndarray, shared_delay_s: float) -> np.ndarray:
    """From rest, a time-invariant model's response to a later drive is the same, later."""
    if shared_delay_s <= 0.0:
        return rec
    return np.column_stack([np.interp(t - shared_delay_s, t, col, left=col[0]) for col in rec.T])


def _huxley_run(model_leg, st, grid, t, cq, ch, fatigue, method, rtol, atol, shared_delay_s, pw_q, pw_h) -> SimResult:
    p = model_leg.to_array(fatigue_params(fatigue))
    if method == "fast":
        rec = np.empty((t.size, N_REC))
        rk4_run(st.x, st.since_s, st.alpha, grid.t_s, grid.h_s, grid.pulse_t_s, cq, ch, p, grid.rec_at, rec)
    else:
        rec = _reference_run(st, grid, cq, ch, p, rtol, atol)
    st.t_ns += grid.duration_ns
    return _result(model_leg, t, _delayed(rec, t, shared_delay_s), pw_q, pw_h, st, method)


def model_fatigue_on(model: MuscleModel, fatigue, what: str = "") -> bool:
    """Whether another model than Huxley's runs its own fatigue: SPEC 2's fitness parameters are the Huxley muscle's,
    so only their defaults (True) or none are taken; ValueError (its message led by ``what``) for others."""
    fat = fatigue_params(fatigue)
    if fat is not None and fat != FatigueParams():
        raise ValueError(f"{what}the {model.name} muscle model tires by its own fatigue (its own parameters), not "
                         f"SPEC 2's FatigueParams: give fatigue=True or False, not {fatigue!r}")
    return fat is not None


def _compiled_run(model: CompiledMuscleModel, leg: LegParams, st: SimState, grid: Grid, t, cq, ch, fatigue, method,
                  rtol, atol, shared_delay_s) -> SimResult:
    """``simulate`` for a leg whose muscles follow another model than Huxley's (``fes_gym.model.muscles``)."""
    p = model.params_array(leg, model_fatigue_on(model, fatigue))
    rec = model.run(st.x, st.since_s, st.alpha, grid, cq, ch, p, method, rtol, atol)
    st.t_ns += grid.duration_ns
    fields_ = model.trajectory(_delayed(rec, t, shared_delay_s), p)
    states = fields_.pop("states")
    return SimResult(t_s=t, **fields_, final_state=st, method=method, muscle_model=model.name, muscle_states=states)


def at_currents(leg: LegParams, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
                currents_ma: dict | None) -> tuple[LegParams, np.ndarray, np.ndarray]:
    """The leg and PW commands that stand for stimulation at ``currents_ma`` (``simulate``): one current moves
    the muscle's curve (``MuscleParams.at_current``); a current that changes within the recording scales
    each PW by its charge factor instead (the same recruitment, pulse by pulse)."""
    muscles, drives = {}, {}
    huxley = leg.muscle_model is None  # another model's curve is not Eq. 3's: its PW is scaled instead
    for m, pw in (("quadriceps", pw_q_us), ("hamstrings", pw_h_us)):
        mus, cur = getattr(leg, m), (currents_ma or {}).get(m)
        levels = np.unique(np.asarray(cur, float)[pw > 0]) if cur is not None and np.ndim(cur) else None
        if (levels is not None and levels.size > 1) or (not huxley and cur is not None):
            muscles[m], drives[m] = mus, pw * mus.charge_factor(cur)
        else:
            one = cur if levels is None else (float(levels[0]) if levels.size else None)
            muscles[m], drives[m] = mus.at_current(one), pw
    return replace(leg, **muscles), drives["quadriceps"], drives["hamstrings"]


def delayed_pw(t_s: np.ndarray, pw_us: np.ndarray, delay_s: float) -> np.ndarray:
    """The PW command arriving delay_s later, linearly interpolated between samples; an instant next to a
    sample without a pulse gets none (an interpolated sliver of a pulse would restart Eq. 5's phase)."""
    if delay_s <= 0.0:
        return pw_us
    x = (t_s - delay_s - t_s[0]) / (t_s[1] - t_s[0])
    k = np.floor(x).astype(np.int64)
    lo, hi = np.clip(k, 0, pw_us.size - 1), np.clip(k + 1, 0, pw_us.size - 1)
    frac = x - k
    out = pw_us[lo] * (1.0 - frac) + pw_us[hi] * frac
    return np.where((k < 0) | (pw_us[lo] <= 0.0) | (pw_us[hi] <= 0.0), 0.0, out)


def delayed_commands(leg: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray,
                     pw_h_us: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The muscles' electromechanical delays (SPEC 3 ``delay_s``), in the one form every user of them shares:
    the delay the stimulated muscles share shifts the whole response (exact from rest, and smooth in the
    delay, which a fit needs); what one muscle has beyond it delays its PW command (``delayed_pw``).
    Returns both commands and the shared delay (s)."""
    delays = leg.delays_s
    stimulated = [m for m, pw in (("quadriceps", pw_q_us), ("hamstrings", pw_h_us)) if np.any(pw > 0)]
    shared_s = min((delays[m] for m in stimulated), default=0.0)
    return (delayed_pw(t_s, pw_q_us, delays["quadriceps"] - shared_s),
            delayed_pw(t_s, pw_h_us, delays["hamstrings"] - shared_s), shared_s)


def nominal_frame(leg: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray, measured_deg: np.ndarray
                  ) -> tuple[LegParams, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A recording seen by the paper's model: the leg without delays and sensor zero, the PW delayed by what
    each muscle's delay has beyond the shared one, the measured angle moved earlier by the shared delay and
    the sensor's zero taken off; ``simulate`` of the returned leg and PW then predicts the returned angle
    as ``simulate`` of ``leg`` predicts ``measured_deg`` (for what fits the paper's model only: the diagnosis).
    Returns the leg, then time, both PW and the angle, without the last samples that the shared delay moves
    past the end of the recording (nothing was measured for them)."""
    t = np.asarray(t_s, float)
    pw_q, pw_h, shared_s = delayed_commands(leg, t, np.asarray(pw_q_us, float), np.asarray(pw_h_us, float))
    measured = np.asarray(measured_deg, float)
    keep = t.size
    if shared_s > 0.0:
        keep = int(np.searchsorted(t + shared_s, t[-1] + 1e-9, side="right"))
        measured = np.interp(t[:keep] + shared_s, t, measured)
    bare = replace(leg, sensor_offset_deg=0.0, quadriceps=replace(leg.quadriceps, delay_s=0.0),
                   hamstrings=replace(leg.hamstrings, delay_s=0.0))
    return bare, t[:keep], pw_q[:keep], pw_h[:keep], measured - leg.sensor_offset_deg


def _reference_run(st: SimState, grid: Grid, cq, ch, p, rtol, atol) -> np.ndarray:
    """LSODA integrated piecewise: each piece lies between pulses and Pi_c breakpoints, so it is smooth
    in Pi_c; sample times are hit exactly. The pulses are the grid's, as in the fast path."""
    rec_t = grid.t_s[grid.sample_step]
    rec = np.empty((rec_t.size, N_REC))
    x = st.x.copy()
    dx = np.empty(N_STATE)
    last = [None if s < 0 else -s for s in st.since_s]  # time of last delivered pulse, t = 0 here
    alpha = st.alpha.copy()
    t_end = float(grid.t_s[-1])
    pulse_t = grid.pulse_t_s
    offs = (QUAD, HAM)

    def rhs(t, y):
        pis = [0.0 if last[m] is None else calcium_phase(t - last[m], p, offs[m]) for m in (0, 1)]
        derivatives(y, pis[0], pis[1], alpha[0], alpha[1], p, dx)
        return dx.copy()

    j = 0
    t = 0.0
    row = 0
    while True:
        while j < len(pulse_t) and pulse_t[j] <= t + 1e-12:
            for m, cmd in ((0, cq[j]), (1, ch[j])):
                alpha[m] = recruitment(cmd, p, offs[m])
                if cmd > 0.0:
                    last[m] = pulse_t[j]
            j += 1
        while row < len(rec_t) and rec_t[row] <= t + 1e-12:
            rec[row, :N_STATE] = x
            rec[row, N_STATE:] = alpha
            row += 1
        if row >= len(rec_t):
            break
        stops = [t_end, pulse_t[j] if j < len(pulse_t) else t_end]
        for m in (0, 1):
            if last[m] is not None:
                tc = p[offs[m] + TAU_C]
                stops += [last[m] + tc, last[m] + tc + p[offs[m] + TAU_R]]
        t_next = min(s for s in stops if s > t + 1e-12)
        t_eval = rec_t[(rec_t > t + 1e-12) & (rec_t < t_next - 1e-12)]
        sol = solve_ivp(rhs, (t, t_next), x, method="LSODA", rtol=rtol, atol=atol,
                        t_eval=np.append(t_eval, t_next))
        if not sol.success:
            raise RuntimeError(f"reference integration failed at t = {t:.4f} s: {sol.message}")
        for k in range(t_eval.size):
            rec[row, :N_STATE] = sol.y[:, k]
            rec[row, N_STATE:] = alpha
            row += 1
        x = sol.y[:, -1].copy()
        t = t_next
    st.x[:] = x
    st.alpha[:] = alpha
    for m in (0, 1):
        st.since_s[m] = -1.0 if last[m] is None else t_end - last[m]
    return rec


class Stepper:
    """Step API: advance one control interval at a time from a state (environment, MPC).

    ``step(pw_q_us, pw_h_us)`` holds the commands for ``control_dt_s`` and returns the new state in
    place; the command is clipped to [0, PW_max] here too, as a last safety net. Each interval's grid
    depends only on where the interval starts in the pulse period, so it is built once per phase.
    """

    def __init__(self, leg: LegParams, *, control_dt_s: float = 0.05, fatigue=None, state: SimState | None = None):
        self.leg = leg
        self.control_dt_s = control_dt_s
        self.dt_ns = round(control_dt_s * NS_PER_S)
        period_ns = NS_PER_S / leg.frequency_hz
        self._period_ns = round(period_ns) if abs(period_ns - round(period_ns)) < 1e-6 else 0  # 0: no exact period
        self.muscles = muscle_model_of(leg)
        self.p = (leg.to_array(fatigue_params(fatigue)) if self.muscles is HUXLEY
                  else self.muscles.params_array(leg, model_fatigue_on(self.muscles, fatigue)))
        self._grids: dict[int, Grid] = {}
        n_pulses = math.ceil(control_dt_s * leg.frequency_hz) + 1
        self._cmd_q = np.zeros(n_pulses)
        self._cmd_h = np.zeros(n_pulses)
        self.state = initial_state(leg) if state is None else state.copy()

    def reset(self, state: SimState | None = None, theta_deg: float | None = None) -> SimState:
        self.state = initial_state(self.leg, theta_deg) if state is None else state.copy()
        return self.state

    def grid_at(self, t_ns: int) -> Grid:
        """The grid of the control interval that starts at ``t_ns`` on the simulation clock."""
        key = t_ns % self._period_ns if self._period_ns else t_ns
        grid = self._grids.get(key)
        if grid is None:
            if len(self._grids) >= GRID_CACHE_SIZE:  # no exact period: intervals rarely repeat
                self._grids.clear()
            grid = self._grids[key] = make_grid(self.leg, (0.0, self.dt_ns / NS_PER_S), t0_ns=t_ns,
                                                max_substep_s=grid_step_s(self.muscles, self.leg, MAX_SUBSTEP_S))
        return grid

    def step(self, pw_q_us: float, pw_h_us: float = 0.0) -> SimState:
        pw_max = self.leg.pw_max_us
        s = self.state
        g = self.grid_at(s.t_ns)
        pw_q, pw_h = min(max(pw_q_us, 0.0), pw_max), min(max(pw_h_us, 0.0), pw_max)
        if self.muscles is HUXLEY:
            rk4_hold(s.x, s.since_s, s.alpha, g.t_s, g.h_s, g.pulse_t_s, pw_q, pw_h, self.p, self._cmd_q, self._cmd_h)
        else:
            n = g.n_pulses
            self._cmd_q[:n], self._cmd_h[:n] = pw_q, pw_h
            self.muscles.run(s.x, s.since_s, s.alpha, g, self._cmd_q[:n], self._cmd_h[:n], self.p, "fast", 0.0, 0.0)
        s.t_ns += self.dt_ns
        return s

    @property
    def torques_nm(self) -> tuple[float, float]:
        """Each muscle's torque on the joint (N m) in the stepper's state, as its muscle model reads it."""
        tq, th, _, _ = self.muscles.torques_fitness(self.state.x, self.p)
        return tq, th


def simulate_batch(
    legs: LegParams | list[LegParams],
    duration_s: float,
    pw_q_pulses_us,
    pw_h_pulses_us=None,
    *,
    sample_dt_s: float = 0.01,
    fatigue: bool | FatigueParams | None = None,
) -> BatchResult:
    """Simulate B pulse patterns (arrays (B, n_pulses), one PW per pulse at k/f) on one leg or B legs,
    from rest, in parallel. Legs must share f and the Pi_c timing (one grid for the batch)."""
    pq = np.atleast_2d(np.asarray(pw_q_pulses_us, float))
    ph = np.zeros_like(pq) if pw_h_pulses_us is None else np.atleast_2d(np.asarray(pw_h_pulses_us, float))
    n_b = pq.shape[0]
    leg_list = [legs] * n_b if isinstance(legs, LegParams) else list(legs)
    if len(leg_list) != n_b or ph.shape != pq.shape:
        raise ValueError("need one leg (or a single leg) and one hamstrings row per quadriceps row")
    if any(leg.muscle_model is not None for leg in leg_list):
        raise ValueError("the batch API simulates the Huxley muscle (SPEC 2); simulate each leg of another muscle "
                         "model with simulate()")
    for leg in leg_list:
        check_pw(pq, leg, "quadriceps PW")
        check_pw(ph, leg, "hamstrings PW")
    if len({_timing(leg) for leg in leg_list}) > 1:
        raise ValueError("all legs of a batch must share the stimulation frequency and Pi_c timing")
    n_rec = int(round(duration_s / sample_dt_s)) + 1
    grid = make_grid(leg_list[0], np.arange(n_rec) * sample_dt_s)
    if pq.shape[1] < grid.n_pulses:
        raise ValueError(f"{duration_s:g} s at {leg_list[0].frequency_hz:g} Hz needs {grid.n_pulses} pulses per row, "
                         f"got {pq.shape[1]}")
    fat = fatigue_params(fatigue)
    x = np.stack([initial_state(leg).x for leg in leg_list])
    since = np.full((n_b, 2), -1.0)
    alpha = np.zeros((n_b, 2))
    p = np.stack([leg.to_array(fat) for leg in leg_list])
    rec = np.empty((n_b, n_rec, N_REC))
    rk4_batch(x, since, alpha, grid.t_s, grid.h_s, grid.pulse_t_s, np.ascontiguousarray(pq), np.ascontiguousarray(ph),
              p, None, None, grid.rec_at, REC_ALL, rec)
    return BatchResult(**_trajectory(np.arange(n_rec) * sample_dt_s, rec, p[:, QUAD + ARM][:, None],
                                     p[:, HAM + ARM][:, None]))


def _timing(leg: LegParams) -> tuple[float, ...]:
    """What a leg's grid depends on besides the sample times."""
    return (leg.frequency_hz, *(v for m in (leg.quadriceps, leg.hamstrings) for v in (m.tau_c_s, m.tau_r_s)))
