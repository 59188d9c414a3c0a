"""A compiled RK4 variant of the knee-FES model that can carry the diagnosis's extra physics.

It reuses ``fes_gym.model.equations`` for every paper equation and adds only what the nominal model
leaves out: a passive joint torque beyond K sin(theta_r), a per-pulse factor on the quadriceps force
capacity (Fcm and Kcm together), and a delay between each pulse and its effect. Steps line up with
the pulses and the Pi_c breakpoints as in ``fes_gym.kernels``; it records only theta and mu_q, and
holds each fitness at or above 0 (a fatigue of curvature < 1, its floor below 0, stops at 0: never a negative capacity).
"""

import math

import numpy as np
from numba import njit, prange

from fes_gym.model.equations import calcium_phase, derivatives, recruitment
from fes_gym.model.layout import FCM, HAM, J, KCM, MU_H, MU_Q, N_STATE, OMEGA, QUAD, THETA, THETA0

PASSIVE_REF_RAD = math.radians(60.0)  # passive torque sizes are quoted at 60 deg of extension from rest
PASSIVE_SINH = 0.0  # candidate form: odd in theta_r, linear near rest, exponential toward both ends
PASSIVE_EXP = 1.0  # second form (used by the generator): one-sided exponential toward full extension
PASSIVE_MIX = 2.0  # candidate form, s = passive[3] in [-1, 1]: s >= 0 (1 - s) x sinh + s x one-sided
# exponential; s < 0 (1 + s) x sinh - s x cubic (a symmetric stiffening with no linear part at rest)
PASSIVE_CUBIC = 3.0  # a further generator form: size x (theta_r / 60 deg)^3 (no exponential at all)
PASSIVE_LEN = 4  # (form, size at 60 deg, width rad, shape)


@njit(cache=True)
def passive_flex_torque(theta, p, passive):
    """Passive torque (N m) pulling toward flexion, beyond K sin(theta_r); passive = (form, size at 60 deg,
    width rad[, shape]). Every form is ``size`` at 60 deg of extension from rest and 0 at rest."""
    size = passive[1]
    if size == 0.0:
        return 0.0
    theta_r = p[THETA0] - theta
    w = passive[2]
    if passive[0] == PASSIVE_SINH:
        return size * math.sinh(theta_r / w) / math.sinh(PASSIVE_REF_RAD / w)
    if passive[0] == PASSIVE_CUBIC:
        return size * (theta_r / PASSIVE_REF_RAD) ** 3
    if passive[0] == PASSIVE_MIX:
        s = passive[3]
        sinh = math.sinh(theta_r / w) / math.sinh(PASSIVE_REF_RAD / w)
        if s < 0.0:
            return size * ((1.0 + s) * sinh - s * (theta_r / PASSIVE_REF_RAD) ** 3)
        return size * ((1.0 - s) * sinh + s * math.expm1(theta_r / w) / math.expm1(PASSIVE_REF_RAD / w))
    return size * (math.exp((theta_r - PASSIVE_REF_RAD) / w) - math.exp(-PASSIVE_REF_RAD / w))


@njit(cache=True)
def _rhs(x, pi_q, pi_h, a_q, a_h, p, passive, dx):
    # a capacity is never below 0: a fitness floor mu_min < 0 (the fatigue candidate with curvature < 1,
    # a linear loss included) stops at 0, where no fibre is left to fatigue (the stages' states as well)
    for m in (MU_Q, MU_H):
        if x[m] < 0.0:
            x[m] = 0.0
    derivatives(x, pi_q, pi_h, a_q, a_h, p, dx)
    for m in (MU_Q, MU_H):
        if x[m] <= 0.0 and dx[m] < 0.0:
            dx[m] = 0.0
    dx[OMEGA] += passive_flex_torque(x[THETA], p, passive) / p[J]  # a flexing torque raises theta''


@njit(cache=True)
def _phase(since, offset_s, h, p, m):
    return calcium_phase(since * h + offset_s if since >= 0 else -1.0, p, m)


@njit(cache=True)
def run_one(x, pw_q, pw_h, gain, delay_steps, n_steps, h, spp, p0, passive, rec_every, out):
    """Advance x from substep 0 over n_steps substeps of h; pulse j arrives at substep j*spp + delay_steps
    with PW pw_q[j], pw_h[j] and sets the quadriceps capacity to gain[j] times its nominal value.
    out[r] = (theta, mu_q) every rec_every substeps."""
    p = p0.copy()
    fcm_q = p0[QUAD + FCM]
    kcm_q = p0[QUAD + KCM]
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    xt = np.empty(N_STATE)
    since_q = -1
    since_h = -1
    a_q = 0.0
    a_h = 0.0
    j = 0
    half = 0.5 * h
    for i in range(n_steps + 1):
        if j < pw_q.shape[0] and i == j * spp + delay_steps:
            p[QUAD + FCM] = fcm_q * gain[j]
            p[QUAD + KCM] = kcm_q * gain[j]
            a_q = recruitment(pw_q[j], p, QUAD)
            a_h = recruitment(pw_h[j], p, HAM)
            if pw_q[j] > 0.0:
                since_q = 0
            if pw_h[j] > 0.0:
                since_h = 0
            j += 1
        if i % rec_every == 0:
            out[i // rec_every, 0] = x[THETA]
            out[i // rec_every, 1] = x[MU_Q]
        if i == n_steps:
            break
        pq0, ph0 = _phase(since_q, 0.0, h, p, QUAD), _phase(since_h, 0.0, h, p, HAM)
        pq1, ph1 = _phase(since_q, half, h, p, QUAD), _phase(since_h, half, h, p, HAM)
        pq2, ph2 = _phase(since_q, h, h, p, QUAD), _phase(since_h, h, h, p, HAM)
        _rhs(x, pq0, ph0, a_q, a_h, p, passive, k1)
        for k in range(N_STATE):  # explicit loops: no temporaries in the hot path
            xt[k] = x[k] + half * k1[k]
        _rhs(xt, pq1, ph1, a_q, a_h, p, passive, k2)
        for k in range(N_STATE):
            xt[k] = x[k] + half * k2[k]
        _rhs(xt, pq1, ph1, a_q, a_h, p, passive, k3)
        for k in range(N_STATE):
            xt[k] = x[k] + h * k3[k]
        _rhs(xt, pq2, ph2, a_q, a_h, p, passive, k4)
        for k in range(N_STATE):
            x[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        for m in (MU_Q, MU_H):
            if x[m] < 0.0:
                x[m] = 0.0
        if since_q >= 0:
            since_q += 1
        if since_h >= 0:
            since_h += 1


@njit(cache=True, parallel=True)
def run_batch(x0, pw_q, pw_h, gain, delay_steps, n_steps, h, spp, p, passive, rec_every, out):
    """``run_one`` per row: x0 (N_STATE,), pw_* (n_pulses,) shared; gain (B, n_pulses), delay_steps (B,),
    p (B, N_PARAMS), passive (B, 3), out (B, n_rec, 2)."""
    for b in prange(p.shape[0]):
        run_one(x0.copy(), pw_q, pw_h, gain[b], delay_steps[b], n_steps, h, spp, p[b], passive[b], rec_every, out[b])
