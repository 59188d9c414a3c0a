"""Ding's muscle model on the knee (Eq. 2 of the paper, ``fes_gym.model.equations.knee_acceleration``): the state
layout, the right-hand side, a fixed-step RK4 on a ``fes_gym.grid.Grid`` (and on the vector env's rows,
``rk4_hold_rows``), a SciPy reference path and the torques and fitness the env reads of a state.

The parameter vector is the Huxley layout's (``fes_gym.model.layout``: its joint block, the moment arms, the
fatigue switch and f), followed by one ``params.SIZE`` block per muscle. Between pulses the model is smooth; a
delivered pulse (PW > 0) adds R_i to the muscle's E (Eq. 1) and sets its PW factor (Ding 2007), which holds until
the next pulse instant (an undelivered one, PW 0, sets it to 0). RK4 steps of the grid (<= its max substep) line up
with every pulse.
"""

import numpy as np
from numba import njit, prange
from scipy.integrate import solve_ivp

from fes_gym.model.equations import knee_acceleration
from fes_gym.model.layout import ARM, FATIGUE_ON, HAM, N_PARAMS, OMEGA, QUAD, THETA
from fes_gym.model.muscles.ding.equations import (
    CN,
    K_M,
    MUSCLE_STATES,
    T1,
    A,
    E,
    F,
    enhancement,
    joint_force,
    muscle_derivatives,
    pulse_width_factor,
)
from fes_gym.model.muscles.ding.params import A_SCALE, SIZE

Q = 2  # quadriceps states x[Q:Q + MUSCLE_STATES]
H = Q + MUSCLE_STATES  # hamstrings
N_STATE = H + MUSCLE_STATES
N_REC = N_STATE + 4  # recorded row: the state, each muscle's PW factor, then each muscle's pull on the joint (N)
DQ = N_PARAMS  # quadriceps block of the parameter vector
DH = N_PARAMS + SIZE
N_PARAMS_DING = N_PARAMS + 2 * SIZE
PULSE_TOL_S = 1e-10  # below the grid's 1 ns resolution


@njit(cache=True, error_model="numpy", fastmath=True)
def derivatives(x, w_q, w_h, p, dx):
    """Right-hand side of the knee moved by both muscles, written into dx."""
    fatigue_on = p[FATIGUE_ON] > 0.0
    muscle_derivatives(x, Q, w_q, p, DQ, fatigue_on, dx)
    muscle_derivatives(x, H, w_h, p, DH, fatigue_on, dx)
    dx[THETA] = x[OMEGA]
    f_q, f_h = joint_forces(x, p)
    dx[OMEGA] = knee_acceleration(x[THETA], x[OMEGA], f_q * p[QUAD + ARM], f_h * p[HAM + ARM], p)


@njit(cache=True, error_model="numpy", fastmath=True)
def joint_forces(x, p):
    """Each muscle's pull on the joint (N) in state x."""
    return (joint_force(x[Q + F], x[THETA], x[OMEGA], p, QUAD), joint_force(x[H + F], x[THETA], x[OMEGA], p, HAM))


@njit(cache=True)
def torques_fitness(x, p):
    """``DingModel.torques_fitness``, compiled (the env's rows call it): each muscle's pull on the joint times its
    moment arm, and its capacity left, A / A_rest (``trajectory()``'s mu_q, mu_h)."""
    f_q, f_h = joint_forces(x, p)
    return f_q * p[QUAD + ARM], f_h * p[HAM + ARM], x[Q + A] / p[DQ + A_SCALE], x[H + A] / p[DH + A_SCALE]


@njit(cache=True, error_model="numpy", fastmath=True)
def _record(rec, r, x, alpha, p):
    rec[r, :N_STATE] = x
    rec[r, N_STATE] = alpha[0]
    rec[r, N_STATE + 1] = alpha[1]
    rec[r, N_STATE + 2], rec[r, N_STATE + 3] = joint_forces(x, p)


@njit(cache=True, error_model="numpy", fastmath=True)
def _deliver(x, since_s, alpha, pw_q_us, pw_h_us, p):
    """A pulse instant: a delivered pulse (PW > 0) adds R_i to E and sets the PW factor; an undelivered one (PW 0)
    sets it to 0, as SPEC 2's PW 0 sets alpha = 0 (by then CN, decaying with tauc, drives little force)."""
    alpha[0] = pulse_width_factor(pw_q_us, p, DQ)  # 0 for PW 0
    if pw_q_us > 0.0:
        x[Q + E] += enhancement(since_s[0], p, DQ)
        since_s[0] = 0.0
    alpha[1] = pulse_width_factor(pw_h_us, p, DH)
    if pw_h_us > 0.0:
        x[H + E] += enhancement(since_s[1], p, DH)
        since_s[1] = 0.0


@njit(cache=True, error_model="numpy", fastmath=True)
def rk4_run(x, since_s, alpha, t_s, h_s, pulse_t_s, pw_q, pw_h, p, rec_at, rec):
    """Advance a whole grid in place: x (N_STATE,), since_s float[2] (time since each muscle's last delivered
    pulse, -1: none), alpha float[2] (each muscle's PW factor). Pulse j (PW pw_q[j], pw_h[j] us) is delivered at
    the boundary at its time; at boundaries with rec_at[i] >= 0, row rec_at[i] of rec gets (state, alpha, pulls)."""
    n_p = pulse_t_s.size
    j = 0
    work = np.empty((5, N_STATE))
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    n = h_s.size
    for i in range(n + 1):
        while j < n_p and pulse_t_s[j] <= t_s[i] + PULSE_TOL_S:
            _deliver(x, since_s, alpha, pw_q[j], pw_h[j], p)
            j += 1
        if rec.shape[0] > 0 and rec_at[i] >= 0:
            _record(rec, rec_at[i], x, alpha, p)
        if i == n:
            break
        h = h_s[i]
        derivatives(x, alpha[0], alpha[1], p, k1)
        for k in range(N_STATE):
            xt[k] = x[k] + 0.5 * h * k1[k]
        derivatives(xt, alpha[0], alpha[1], p, k2)
        for k in range(N_STATE):
            xt[k] = x[k] + 0.5 * h * k2[k]
        derivatives(xt, alpha[0], alpha[1], p, k3)
        for k in range(N_STATE):
            xt[k] = x[k] + h * k3[k]
        derivatives(xt, alpha[0], alpha[1], p, k4)
        for k in range(N_STATE):
            x[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        for m in range(2):
            if since_s[m] >= 0.0:
                since_s[m] += h


@njit(cache=True, parallel=True, error_model="numpy", fastmath=True)
def rk4_hold_rows(x, since_s, alpha, active, grid_of_row, t_all, h_all, pulse_all, t_start, h_start, pulse_start,
                  pw_q_us, pw_h_us, p, buf_q, buf_h):
    """``DingModel.hold_rows``: ``fes_gym.kernels.rk4_hold_rows`` for rows in this layout, each active row's
    control interval on its own grid g = grid_of_row[b], its command held for every pulse, by ``rk4_run`` (what
    ``Stepper.step`` runs for one such leg). Rows run in parallel."""
    no_rec_at = np.empty(0, np.int64)
    no_rec = np.empty((0, N_REC))
    for b in prange(x.shape[0]):
        if not active[b]:
            continue
        g = grid_of_row[b]
        buf_q[b, :] = pw_q_us[b]
        buf_h[b, :] = pw_h_us[b]
        rk4_run(x[b], since_s[b], alpha[b], t_all[t_start[g]:t_start[g + 1]], h_all[h_start[g]:h_start[g + 1]],
                pulse_all[pulse_start[g]:pulse_start[g + 1]], buf_q[b], buf_h[b], p[b], no_rec_at, no_rec)


def reference_run(x, since_s, alpha, grid, pw_q, pw_h, p, rtol, atol) -> np.ndarray:
    """LSODA between pulses (the model is smooth there), the samples hit exactly; x, since_s, alpha advanced in
    place. Returns the recorded rows (n_samples, N_REC)."""
    rec_t = grid.t_s[grid.sample_step]
    rec = np.empty((rec_t.size, N_REC))
    pulse_t = grid.pulse_t_s
    t_end = float(grid.t_s[-1])
    dx = np.empty(N_STATE)

    def rhs(_t, y):
        derivatives(y, alpha[0], alpha[1], p, dx)
        return dx.copy()

    j = row = 0
    t = 0.0
    while True:
        while j < pulse_t.size and pulse_t[j] <= t + PULSE_TOL_S:
            _deliver(x, since_s, alpha, pw_q[j], pw_h[j], p)
            j += 1
        while row < rec_t.size and rec_t[row] <= t + PULSE_TOL_S:
            _record(rec, row, x, alpha, p)
            row += 1
        if row >= rec_t.size:
            break
        t_next = min(t_end, pulse_t[j]) if j < pulse_t.size else t_end
        inside = rec_t[(rec_t > t + PULSE_TOL_S) & (rec_t < t_next - PULSE_TOL_S)]
        sol = solve_ivp(rhs, (t, t_next), x, method="LSODA", rtol=rtol, atol=atol, t_eval=np.append(inside, t_next))
        if not sol.success:
            raise RuntimeError(f"reference integration failed at t = {t:.4f} s: {sol.message}")
        for k in range(inside.size):
            _record(rec, row, np.ascontiguousarray(sol.y[:, k]), alpha, p)
            row += 1
        x[:] = sol.y[:, -1]
        since_s[since_s >= 0.0] += t_next - t
        t = t_next
    return rec


STATE_COLUMNS = {"e": E, "cn": CN, "force_n": F, "a_n_per_s": A, "tau1_s": T1, "km": K_M}  # per muscle, from Q or H
