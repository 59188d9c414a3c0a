"""Joint torques outside the paper's model and the diagnosis' vocabulary: the terms its discovery regresses
the residual torque on (SPEC §6 ``discovered``), kept in the model package so that the one integrator
(``fes_gym.kernels``) can carry the terms found.

Not paper equations. A term is (form, parameter); its torque is coefficient x ``term_value`` (N m, positive
toward flexion, as ``passive_flex_torque``). theta is the knee angle (rad, 0 = full extension), theta_r =
theta0 - theta the extension from rest, omega = theta' (rad/s, > 0 flexing), and the activation a = Fc_q / Fcm_q
the quadriceps' force as a share of its capacity.
"""

import math

from numba import njit

from fes_gym.model.layout import FC_Q, FCM, OMEGA, QUAD, THETA, THETA0

TERM_ANGLE = 0.0  # theta_r (rad)
TERM_VELOCITY = 1.0  # omega (rad/s)
TERM_EXTENSION_ABOVE = 2.0  # max(-omega - v0, 0): extension speed beyond v0 = parameter (rad/s)
TERM_FLEXION_ABOVE = 3.0  # max(omega - v0, 0): flexion speed beyond v0
TERM_COULOMB = 4.0  # tanh(omega / parameter): the sign of velocity, smoothed over parameter (rad/s)
TERM_EXTENSION_STOP = 5.0  # max(parameter - theta, 0): depth (rad) beyond a limit near full extension
TERM_EXTENSION_EXP = 6.0  # exp(-theta / parameter): stiffening toward full extension over a width (rad)
TERM_ACT_ANGLE = 7.0  # a x theta_r
TERM_ACT_VELOCITY = 8.0  # a x omega
TERM_LEN = 3  # a term slot: (form, coefficient, parameter)


@njit(cache=True, error_model="numpy", fastmath=True)
def term_value(form, param, theta, omega, act, theta0):
    """The value of one term (its unit per the form) at this state."""
    if form == TERM_ANGLE:
        return theta0 - theta
    if form == TERM_VELOCITY:
        return omega
    if form == TERM_EXTENSION_ABOVE:
        return max(-omega - param, 0.0)
    if form == TERM_FLEXION_ABOVE:
        return max(omega - param, 0.0)
    if form == TERM_COULOMB:
        return math.tanh(omega / param)
    if form == TERM_EXTENSION_STOP:
        return max(param - theta, 0.0)
    if form == TERM_EXTENSION_EXP:
        return math.exp(-theta / param)
    if form == TERM_ACT_ANGLE:
        return act * (theta0 - theta)
    return act * omega


@njit(cache=True, error_model="numpy", fastmath=True)
def terms_torque(x, p, terms):
    """Torque (N m, toward flexion) of the term slots ``terms`` (form, coefficient, parameter, ...) at state x."""
    torque = 0.0
    act = x[FC_Q] / p[QUAD + FCM]
    for i in range(0, terms.size, TERM_LEN):
        if terms[i + 1] != 0.0:
            torque += terms[i + 1] * term_value(terms[i], terms[i + 2], x[THETA], x[OMEGA], act, p[THETA0])
    return torque


@njit(cache=True, error_model="numpy", fastmath=True)
def term_column(form, param, theta, omega, act, theta0, out):
    """``term_value`` along arrays of samples, written into out."""
    for i in range(theta.size):
        out[i] = term_value(form, param, theta[i], omega[i], act[i], theta0)
