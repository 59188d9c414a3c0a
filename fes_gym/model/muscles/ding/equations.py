"""The equations of Ding's muscle model, each in one place: Ding et al. 2003 (force and fatigue) with the
pulse-width dependence of A from Ding et al. 2007, numbered as cocofest cites them.

Per muscle the state is (E, CN, F, A, tau1, Km): E is Eq. 1's sum of pulse terms, sum_i R_i exp(-(t - t_i)/tauc),
held as a state that decays with tauc and jumps by R_i at each delivered pulse (the same sum, in constant
memory); CN the normalised Ca2+-troponin complex, F the isometric force (N), and A, tau1, Km the fatigue states.

On the knee, the muscle pulls with F Fl(l) Fv(v), F at the fibre's length and speed: the Hill-type curves of
De Groote et al. 2016 that cocofest pairs with Ding's model (cocofest scales dF/dt by them; here the force on the
joint is scaled, so that a muscle relaxes at its own rate at any length). l is the fibre length over its optimal
length, the paper's geometry giving both (Eq. 1, rigid tendon: l = 1 + (L - L0) / Lc0); v the fibre's speed in
optimal lengths per second over ``MAX_SHORTENING_PER_S``. These pairings are plausible values, not Ding's.
"""

import math

from numba import njit

from fes_gym.model.equations import muscle_length
from fes_gym.model.layout import ARM, L0, LC0, SIGN
from fes_gym.model.muscles.ding.params import (
    A_SCALE,
    ALPHA_A,
    ALPHA_KM,
    ALPHA_TAU1,
    KM,
    PD0,
    PDT,
    R0,
    TAU1,
    TAU2,
    TAU_C,
    TAU_FAT,
)

MAX_SHORTENING_PER_S = 10.0  # fibre speed (optimal lengths/s) at which force vanishes (cocofest's constant)

# a muscle's slots in the state vector, from its first
E, CN, F, A, T1, K_M = 0, 1, 2, 3, 4, 5
MUSCLE_STATES = 6


@njit(cache=True, error_model="numpy", fastmath=True)
def pulse_width_factor(pw_us, p, d):
    """Ding 2007: A(PD) = A_scale (1 - exp(-(PD - PD0) / PDt)), as the factor on A; 0 at or below PD0."""
    if pw_us <= p[d + PD0]:
        return 0.0
    return 1.0 - math.exp(-(pw_us - p[d + PD0]) / p[d + PDT])


@njit(cache=True, error_model="numpy", fastmath=True)
def enhancement(interval_s, p, d):
    """Eq. 1: R_i = 1 + (R0 - 1) exp(-(t_i - t_(i-1)) / tauc); the first pulse (interval < 0) has R_1 = 1."""
    if interval_s < 0.0:
        return 1.0
    return 1.0 + (p[d + R0] - 1.0) * math.exp(-interval_s / p[d + TAU_C])


@njit(cache=True, error_model="numpy", fastmath=True)
def muscle_derivatives(x, k, w, p, d, fatigue_on, dx):
    """d/dt of one muscle's states x[k:k + 6] into dx[k:k + 6]; w is the PW factor of the last pulse instant."""
    tau_c = p[d + TAU_C]
    cn = x[k + CN]
    force = x[k + F]
    km = x[k + K_M]
    s = cn / (km + cn) if cn > 0.0 else 0.0
    dx[k + E] = -x[k + E] / tau_c  # Eq. 1's pulse terms decay with tauc
    dx[k + CN] = (x[k + E] - cn) / tau_c  # Eq. 1
    dx[k + F] = w * x[k + A] * s - force / (x[k + T1] + p[d + TAU2] * s)  # Eq. 2, A at the PW (Ding 2007)
    if fatigue_on:
        tau_fat = p[d + TAU_FAT]
        dx[k + A] = -(x[k + A] - p[d + A_SCALE]) / tau_fat + p[d + ALPHA_A] * force  # Eq. 5
        dx[k + T1] = -(x[k + T1] - p[d + TAU1]) / tau_fat + p[d + ALPHA_TAU1] * force  # Eq. 9
        dx[k + K_M] = -(km - p[d + KM]) / tau_fat + p[d + ALPHA_KM] * force  # Eq. 11
    else:
        dx[k + A] = 0.0
        dx[k + T1] = 0.0
        dx[k + K_M] = 0.0


@njit(cache=True, error_model="numpy", fastmath=True)
def force_length(l_norm):
    """De Groote et al. 2016's active force-length curve at the normalised fibre length l_norm (1 near its peak)."""
    out = 0.0
    for b1, b2, b3, b4 in ((0.815, 1.055, 0.162, 0.063), (0.433, 0.717, -0.030, 0.200), (0.100, 1.000, 0.354, 0.0)):
        width = b3 + b4 * l_norm
        out += b1 * math.exp(-0.5 * (l_norm - b2) ** 2 / (width * width))
    return out


@njit(cache=True, error_model="numpy", fastmath=True)
def force_velocity(v_norm):
    """De Groote et al. 2016's force-velocity curve: 1 at rest, 0 shortening at the maximal speed (v_norm = -1),
    above 1 lengthening."""
    a = -8.149 * v_norm - 0.374
    return -0.318 * math.log(a + math.sqrt(a * a + 1.0)) + 0.886


@njit(cache=True, error_model="numpy", fastmath=True)
def joint_force(force_n, theta, omega, p, m):
    """The pull on the joint (N) of a muscle (Huxley block offset m: its geometry) whose isometric force is force_n."""
    l_norm = 1.0 + (muscle_length(theta, p, m) - p[m + L0]) / p[m + LC0]
    v_norm = p[m + SIGN] * p[m + ARM] * omega / p[m + LC0] / MAX_SHORTENING_PER_S
    return force_n * force_length(l_norm) * max(force_velocity(v_norm), 0.0)
