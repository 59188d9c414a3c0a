"""The one compiled integrator: fixed-step RK4 on a ``fes_gym.grid.Grid``, whose steps line up with every pulse phase.

Each step lies between two boundaries of samples, pulses and Pi_c breakpoints, so within a step Pi_c is
a single polynomial piece and RK4 keeps its order; only the |eps_c'| and sign(N) switches are stepped
across. Optional inputs carry what the nominal model leaves out (the diagnosis' effects); their
default, ``None``, is the nominal model (and compiles to the nominal code, with no test in the loop):

- ``gain`` (n_pulses, 2 or 3): per pulse and muscle, a factor on that muscle's force capacity (Fcm and Kcm
  together), set when the pulse arrives; a third column is a joint torque (N m, toward flexion) in force from
  the arrival of that quadriceps pulse to the next one's (a slow torque the stimulation drives: a tone).
- ``extra`` (N_EXTRA,): each muscle's electromechanical delay (s, the pulse arrives that much later), an
  extra joint damping (N m s/rad, added to B), a fitness floor (mu held >= it; ``NO_FLOOR``: not held) and a
  passive torque beyond K sin(theta_r) (``fes_gym.model.passive``), then N_TERMS slots of joint torque terms
  outside the vocabulary (``fes_gym.model.terms``: what the diagnosis discovers; coefficient 0: none).
"""

import numpy as np
from numba import njit, prange

from fes_gym.model.equations import calcium_phase, derivatives, recruitment
from fes_gym.model.layout import FCM, HAM, KCM, MU_H, MU_Q, N_STATE, OMEGA, QUAD, THETA, J
from fes_gym.model.passive import PASSIVE_LEN, passive_flex_torque
from fes_gym.model.terms import TERM_LEN, terms_torque

N_REC = N_STATE + 2  # recorded row: the state, then alpha_q, alpha_h
N_WORK = 5  # rk4_core's scratch vectors (the four slopes and the trial state)
REC_ALL = np.arange(N_REC)  # record every column

DELAY_Q_S = 0  # quadriceps electromechanical delay (s)
DELAY_H_S = 1  # hamstrings electromechanical delay (s)
EXTRA_DAMPING_NMS = 2  # joint damping added to B (N m s/rad)
MU_FLOOR = 3  # fitness floor (NO_FLOOR: none)
NO_FLOOR = -1e30  # finite: fastmath assumes no infinities
PASSIVE = 4  # PASSIVE_LEN slots: (form, size at 60 deg, width rad, shape) of passive_flex_torque
TERMS = PASSIVE + PASSIVE_LEN  # N_TERMS slots of (form, coefficient, parameter) of terms_torque
N_TERMS = 4
N_EXTRA = TERMS + N_TERMS * TERM_LEN
ARRIVAL_TOL_S = 1e-10  # below the grid's 1 ns resolution, above the rounding of pulse time + delay


def nominal_extra() -> np.ndarray:
    """The ``extra`` vector of the nominal model: no delay, no extra damping, no floor, no passive torque."""
    e = np.zeros(N_EXTRA)
    e[MU_FLOOR] = NO_FLOOR
    return e


NOMINAL_EXTRA = nominal_extra()


@njit(cache=True, error_model="numpy", fastmath=True)
def _record(rec, row, x, alpha, cols):
    for c in range(cols.size):
        k = cols[c]
        rec[row, c] = x[k] if k < N_STATE else alpha[k - N_STATE]


@njit(cache=True, error_model="numpy", fastmath=True)
def _hold_floor(x, extra):
    """A capacity held at its floor: no fibre left to fatigue (the stages' states as well)."""
    if extra is None:  # the nominal model: compiled to nothing
        return
    floor = extra[MU_FLOOR]
    if floor > NO_FLOOR:
        x[MU_Q] = max(x[MU_Q], floor)
        x[MU_H] = max(x[MU_H], floor)


@njit(cache=True, error_model="numpy", fastmath=True)
def _extra_terms(x, p, extra, dx, gain, j_q):
    """What ``extra`` and the joint torque of the last quadriceps pulse that arrived (pulse j_q - 1, ``gain``'s
    third column) add to the nominal right-hand side dx."""
    if extra is None:  # the nominal model: compiled to nothing
        return
    if gain is not None:
        if gain.shape[1] > 2 and j_q > 0:
            dx[OMEGA] += gain[j_q - 1, 2] / p[J]
    floor = extra[MU_FLOOR]
    if floor > NO_FLOOR:
        for m in (MU_Q, MU_H):
            if x[m] <= floor and dx[m] < 0.0:
                dx[m] = 0.0
    if extra[PASSIVE + 1] != 0.0 or extra[EXTRA_DAMPING_NMS] != 0.0:
        # a flexing torque raises theta''; damping opposes theta'
        torque = passive_flex_torque(x[THETA], p, extra[PASSIVE:]) - extra[EXTRA_DAMPING_NMS] * x[OMEGA]
        dx[OMEGA] += torque / p[J]
    if extra[TERMS + 1] != 0.0:  # terms fill their slots from the first
        dx[OMEGA] += terms_torque(x, p, extra[TERMS:]) / p[J]


@njit(cache=True, error_model="numpy", fastmath=True)
def _phase(s, offset_s, p, m):
    return calcium_phase(s + offset_s if s >= 0.0 else -1.0, p, m)


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")  # inlined: a call per step costs
def _deliver_due(m, j, n_p, reach_s, pulse_t_s, delay_s, pw_us, p, p0, gain, alpha, since_s):
    """Pulses j, j + 1, ... that reach muscle m (offset QUAD or HAM) by reach_s: gain, recruitment,
    phase restart (PW 0: not delivered, alpha 0). Returns the next pulse not yet arrived."""
    k = m // HAM
    while j < n_p and pulse_t_s[j] + delay_s <= reach_s:
        if gain is not None:
            p[m + FCM] = p0[m + FCM] * gain[j, k]
            p[m + KCM] = p0[m + KCM] * gain[j, k]
        alpha[k] = recruitment(pw_us[j], p, m)
        if pw_us[j] > 0.0:
            since_s[k] = 0.0
        j += 1
    return j


@njit(cache=True, error_model="numpy", fastmath=True)
def _delays(extra):
    if extra is None:
        return 0.0, 0.0
    return extra[DELAY_Q_S], extra[DELAY_H_S]


@njit(cache=True, error_model="numpy", fastmath=True)
def _first_pending(pulse_t_s, t_s, i0, delay_s):
    """The first pulse a run from boundary i0 delivers: one that reached the muscle at or before the
    previous boundary was delivered by an earlier run."""
    if i0 > 0:
        return np.searchsorted(pulse_t_s, t_s[i0 - 1] + ARRIVAL_TOL_S - delay_s, side="right")
    return np.searchsorted(pulse_t_s, t_s[0] - ARRIVAL_TOL_S - delay_s)


@njit(cache=True, error_model="numpy", fastmath=True)
def rk4_core(x, since_s, alpha, t_s, h_s, i0, i1, pulse_t_s, pw_q, pw_h, p0, gain, extra, rec_at, rec_cols, rec,
             work=None):
    """Advance steps i0 .. i1 - 1 of a grid (t_s, h_s, pulse_t_s) in place.

    x: state (N_STATE,); since_s: float[2] time since each muscle's last delivered pulse (-1: none);
    alpha: recruitment in force per muscle. Pulse j (PW pw_q[j], pw_h[j] us) reaches muscle m at the
    first boundary at or after pulse_t_s[j] + its delay (on the grid when the grid was built with the
    delay); one that reached it at or before t_s[i0 - 1] was delivered by an earlier run. At boundaries
    i0 .. i1 with rec_at[i] >= 0, row rec_at[i] of rec gets the columns rec_cols of (state, alpha_q, alpha_h).
    work: (N_WORK, N_STATE) scratch, or None to allocate it (costs a quarter of a 50 ms run: short runs pass one).
    """
    p = p0 if gain is None else p0.copy()  # the gains write the capacities of a copy
    d_q, d_h = _delays(extra)
    n_p = pulse_t_s.shape[0]
    j_q = _first_pending(pulse_t_s, t_s, i0, d_q)
    j_h = _first_pending(pulse_t_s, t_s, i0, d_h)
    if work is None:
        work = np.empty((N_WORK, N_STATE))
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    for i in range(i0, i1 + 1):
        if i < i1:
            reach = t_s[i] + ARRIVAL_TOL_S
            j_q = _deliver_due(QUAD, j_q, n_p, reach, pulse_t_s, d_q, pw_q, p, p0, gain, alpha, since_s)
            j_h = _deliver_due(HAM, j_h, n_p, reach, pulse_t_s, d_h, pw_h, p, p0, gain, alpha, since_s)
        if rec.shape[0] > 0 and rec_at[i] >= 0:
            _record(rec, rec_at[i], x, alpha, rec_cols)
        if i == i1:
            break
        h = h_s[i]
        half = 0.5 * h
        s_q = since_s[0]
        s_h = since_s[1]
        pq0, ph0 = _phase(s_q, 0.0, p, QUAD), _phase(s_h, 0.0, p, HAM)
        pq1, ph1 = _phase(s_q, half, p, QUAD), _phase(s_h, half, p, HAM)
        pq2, ph2 = _phase(s_q, h, p, QUAD), _phase(s_h, h, p, HAM)
        _hold_floor(x, extra)
        derivatives(x, pq0, ph0, alpha[0], alpha[1], p, k1)
        _extra_terms(x, p, extra, k1, gain, j_q)
        for k in range(N_STATE):  # explicit loops: no temporaries in the hot path
            xt[k] = x[k] + half * k1[k]
        _hold_floor(xt, extra)
        derivatives(xt, pq1, ph1, alpha[0], alpha[1], p, k2)
        _extra_terms(xt, p, extra, k2, gain, j_q)
        for k in range(N_STATE):
            xt[k] = x[k] + half * k2[k]
        _hold_floor(xt, extra)
        derivatives(xt, pq1, ph1, alpha[0], alpha[1], p, k3)
        _extra_terms(xt, p, extra, k3, gain, j_q)
        for k in range(N_STATE):
            xt[k] = x[k] + h * k3[k]
        _hold_floor(xt, extra)
        derivatives(xt, pq2, ph2, alpha[0], alpha[1], p, k4)
        _extra_terms(xt, p, extra, k4, gain, j_q)
        for k in range(N_STATE):
            x[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        _hold_floor(x, extra)
        if s_q >= 0.0:
            since_s[0] = s_q + h
        if s_h >= 0.0:
            since_s[1] = s_h + h


@njit(cache=True, error_model="numpy", fastmath=True)
def rk4_run(x, since_s, alpha, t_s, h_s, pulse_t_s, pw_q, pw_h, p, rec_at, rec):
    """The nominal model over a whole grid, every column recorded (``rk4_core`` with the defaults)."""
    rk4_core(x, since_s, alpha, t_s, h_s, 0, h_s.size, pulse_t_s, pw_q, pw_h, p, None, None, rec_at,
             REC_ALL, rec)


@njit(cache=True, error_model="numpy", fastmath=True)
def rk4_hold(x, since_s, alpha, t_s, h_s, pulse_t_s, pw_q_us, pw_h_us, p, buf_q, buf_h):
    """The nominal model over a whole grid with one command held for every pulse, nothing recorded (the step API)."""
    buf_q[:] = pw_q_us
    buf_h[:] = pw_h_us
    rk4_core(x, since_s, alpha, t_s, h_s, 0, h_s.size, pulse_t_s, buf_q, buf_h, p, None, None, np.empty(0, np.int64),
             REC_ALL, np.empty((0, N_REC)))


@njit(cache=True, parallel=True, error_model="numpy", fastmath=True)
def rk4_batch(x, since_s, alpha, t_s, h_s, pulse_t_s, pw_q, pw_h, p, gain, extra, rec_at, rec_cols, rec):
    """``rk4_core`` over a whole grid for a batch: x (B, N_STATE), since_s (B, 2), alpha (B, 2), pw_* (B, n_pulses),
    p (B, N_PARAMS), gain (B, n_pulses, 2 or 3) or None, extra (B, N_EXTRA) or None, rec (B, n_rec, rec_cols.size).
    Rows run in parallel."""
    for b in prange(x.shape[0]):
        if extra is None:
            rk4_core(x[b], since_s[b], alpha[b], t_s, h_s, 0, h_s.size, pulse_t_s, pw_q[b], pw_h[b], p[b], None, None,
                     rec_at, rec_cols, rec[b])
        elif gain is None:
            rk4_core(x[b], since_s[b], alpha[b], t_s, h_s, 0, h_s.size, pulse_t_s, pw_q[b], pw_h[b], p[b], None,
                     extra[b], rec_at, rec_cols, rec[b])
        else:
            rk4_core(x[b], since_s[b], alpha[b], t_s, h_s, 0, h_s.size, pulse_t_s, pw_q[b], pw_h[b], p[b], gain[b],
                     extra[b], rec_at, rec_cols, rec[b])


@njit(cache=True, parallel=True, error_model="numpy", fastmath=True)
def rk4_hold_rows(x, since_s, alpha, active, grid_of_row, t_all, h_all, pulse_all, t_start, h_start, pulse_start,
                  pw_q_us, pw_h_us, p, buf_q, buf_h, work):
    """``rk4_hold`` for the active rows of a batch, each on its own control-interval grid, in one call (the
    vector environment's step). Row b integrates grid g = grid_of_row[b]: boundaries t_all[t_start[g]:t_start[g + 1]],
    steps h_all[h_start[g]:h_start[g + 1]], pulses pulse_all[pulse_start[g]:pulse_start[g + 1]]; its command
    (pw_q_us[b], pw_h_us[b]) is held for every pulse. buf_q, buf_h: (B, max pulses per grid) and work
    (B, N_WORK, N_STATE) scratch. Rows run in parallel."""
    no_rec_at = np.empty(0, np.int64)
    no_rec = np.empty((0, N_REC))
    for b in prange(x.shape[0]):
        if not active[b]:
            continue
        g = grid_of_row[b]
        t_s = t_all[t_start[g]:t_start[g + 1]]
        h_s = h_all[h_start[g]:h_start[g + 1]]
        pulse_t_s = pulse_all[pulse_start[g]:pulse_start[g + 1]]
        buf_q[b, :] = pw_q_us[b]
        buf_h[b, :] = pw_h_us[b]
        rk4_core(x[b], since_s[b], alpha[b], t_s, h_s, 0, h_s.size, pulse_t_s, buf_q[b], buf_h[b], p[b], None, None,
                 no_rec_at, REC_ALL, no_rec, work[b])
