"""The equations of the knee-FES model, each in one place (Benoussaad et al. 2015, as SPEC fixes it).

Plain Numba-compiled scalar functions: the fast fixed-step integrator and the SciPy reference path
both call these, so the physics exists exactly once.
"""

import math

import numpy as np
from numba import njit

from fes_gym.model.layout import (
    ARM,
    B_FL,
    C1,
    C2,
    C3,
    EPSC_H,
    EPSC_Q,
    FATIGUE_ON,
    FC_H,
    FC_Q,
    FCM,
    HAM,
    KC_H,
    KC_Q,
    KCM,
    KS,
    L0,
    LC0,
    LEXT,
    MU_H,
    MU_MIN,
    MU_Q,
    OMEGA,
    PW_SCALE,
    QUAD,
    SIGN,
    T_FAT,
    T_REC,
    TAU_C,
    TAU_R,
    THETA,
    THETA0,
    UC,
    UR,
    B,
    J,
    K,
)


@njit(cache=True, error_model="numpy", fastmath=True)
def recruitment(pw_us, p, m):
    """Eq. 3: fraction of fibres recruited by a pulse of width pw_us; an undelivered pulse (PW=0) gives 0.

    PW is normalised by the leg's recruitment scale, not clipped: a recording's PW above the safety
    limit (SPEC 1) acts as recorded; what is delivered is clipped before it gets here."""
    if pw_us <= 0.0:
        return 0.0
    x = pw_us / p[PW_SCALE]
    return p[m + C1] / (1.0 + math.exp(p[m + C2] * (p[m + C3] - x)))


def recruitment_inverse_pw_us(alpha, c1, c2, c3, pw_scale_us):
    """Eq. 3 solved for PW: the pulse width (us) that recruits the fraction alpha (0 < alpha < c1)."""
    return pw_scale_us * (c3 + math.log(alpha / (c1 - alpha)) / c2)


@njit(cache=True, error_model="numpy", fastmath=True)
def calcium_phase(s, p, m):
    """Eq. 5: Pi_c at time s since the muscle's last delivered pulse (s < 0: no pulse yet)."""
    if s < 0.0:
        return 0.0
    tau_c = p[m + TAU_C]
    if s < tau_c:
        return 1.0
    tau_r = p[m + TAU_R]
    if s < tau_c + tau_r:
        return (tau_r - (s - tau_c)) / tau_r
    return 0.0


@njit(cache=True, error_model="numpy", fastmath=True)
def chemical_rate(pi_c, p, m):
    """Eq. 4: u = Pi_c Uc + (1 - Pi_c) Ur."""
    return pi_c * p[m + UC] + (1.0 - pi_c) * p[m + UR]


@njit(cache=True, error_model="numpy", fastmath=True)
def force_length(epsc, p, m):
    """Eq. 7: Fl(eps_c) = exp(-(eps_c / b)^2)."""
    r = epsc / p[m + B_FL]
    return math.exp(-r * r)


@njit(cache=True, error_model="numpy", fastmath=True)
def muscle_length(theta, p, m):
    """Eq. 1: L_q = L_q,ext + r1 theta, L_h = L_h,ext - r2 theta."""
    return p[m + LEXT] + p[m + SIGN] * p[m + ARM] * theta


@njit(cache=True, error_model="numpy", fastmath=True)
def rest_strain(theta, p, m):
    """SPEC initial state: eps_c such that the series element is slack (Fc = 0)."""
    return (muscle_length(theta, p, m) - p[m + L0]) / p[m + LC0]


@njit(cache=True, error_model="numpy", fastmath=True)
def series_force(theta, epsc, p, m):
    """SPEC consistency: Fc = ks (L - Lc - Ls0), Ls0 = L0 - Lc0, Lc = Lc0 (1 + eps_c)."""
    lc = p[m + LC0] * (1.0 + epsc)
    return p[m + KS] * (muscle_length(theta, p, m) - lc - (p[m + L0] - p[m + LC0]))


@njit(cache=True, error_model="numpy", fastmath=True)
def contractile_element(kc, fc, epsc, mu, omega, pi_c, alpha, p, m):
    """Eqs. 6, 8, 9 (and SPEC's fatigue): time derivatives of (Kc, Fc, eps_c, mu) for one muscle."""
    fcm = mu * p[m + FCM]
    kcm = mu * p[m + KCM]
    u = chemical_rate(pi_c, p, m)
    activation = alpha * pi_c
    # exp() only when the muscle is driven: most of each pulse period Pi_c = 0
    drive = activation * force_length(epsc, p, m) * p[m + UC] if activation > 0.0 else 0.0
    d = drive * fcm
    lc0 = p[m + LC0]
    # ks L0 eps' with eps' = +-r theta' / L0 (Eq. 1)
    n = p[m + KS] * p[m + SIGN] * p[m + ARM] * omega + fc * u - d
    sv = np.sign(n)  # Eq. 9
    depsc = n / (p[m + KS] * lc0 + kc * lc0 - sv * fc)  # Eq. 8
    rate = u + abs(depsc)
    dkc = -rate * kc + drive * kcm  # Eq. 6, stiffness
    dfc = -rate * fc + d + kc * lc0 * depsc  # Eq. 6, force
    dmu = 0.0
    if p[FATIGUE_ON] > 0.0:
        # SPEC 2: Riener-type fitness, a = alpha Pi_c
        dmu = (p[m + MU_MIN] - mu) * activation / p[m + T_FAT] + (1.0 - mu) * (1.0 - activation) / p[m + T_REC]
    return dkc, dfc, depsc, dmu


@njit(cache=True, error_model="numpy", fastmath=True)
def knee_acceleration(theta, omega, tq, th, p):
    """Eq. 2: J theta_r'' + B theta_r' + K sin(theta_r) = Tq - Th, theta_r = theta0 - theta; returns theta''."""
    theta_r = p[THETA0] - theta
    return (th - tq - p[B] * omega + p[K] * math.sin(theta_r)) / p[J]


@njit(cache=True, error_model="numpy", fastmath=True)
def derivatives(x, pi_q, pi_h, alpha_q, alpha_h, p, dx):
    """Right-hand side of the whole knee-FES system, written into dx."""
    theta = x[THETA]
    omega = x[OMEGA]
    dkq, dfq, deq, dmq = contractile_element(x[KC_Q], x[FC_Q], x[EPSC_Q], x[MU_Q], omega, pi_q, alpha_q, p, QUAD)
    dkh, dfh, deh, dmh = contractile_element(x[KC_H], x[FC_H], x[EPSC_H], x[MU_H], omega, pi_h, alpha_h, p, HAM)
    tq = x[FC_Q] * p[QUAD + ARM]
    th = x[FC_H] * p[HAM + ARM]
    dx[THETA] = omega
    dx[OMEGA] = knee_acceleration(theta, omega, tq, th, p)
    dx[KC_Q] = dkq
    dx[FC_Q] = dfq
    dx[EPSC_Q] = deq
    dx[KC_H] = dkh
    dx[FC_H] = dfh
    dx[EPSC_H] = deh
    dx[MU_Q] = dmq
    dx[MU_H] = dmh
