"""Passive joint torques beyond the paper's K sin(theta_r): the forms the diagnosis fits and generates.

Not a paper equation (the paper folds the parallel element into B and K, SPEC 2): these are the candidate
forms of SPEC 6's ``passive_stiffness``, kept in the model package so that the one integrator
(``fes_gym.kernels``) can carry them. ``passive`` is a float vector (form, size at 60 deg, width rad, shape).
"""

import math

from numba import njit

from fes_gym.model.layout import THETA0

PASSIVE_REF_RAD = math.radians(60.0)  # passive torque sizes are quoted at 60 deg of extension from rest
PASSIVE_SINH = 0.0  # odd in theta_r, linear near rest, exponential toward both ends
PASSIVE_EXP = 1.0  # one-sided exponential toward full extension
# shape s in [-1, 1]: s >= 0 (1 - s) x sinh + s x one-sided exponential; s < 0 (1 + s) x sinh - s x cubic
PASSIVE_MIX = 2.0
PASSIVE_CUBIC = 3.0  # size x (theta_r / 60 deg)^3: a symmetric stiffening with no linear part at rest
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
