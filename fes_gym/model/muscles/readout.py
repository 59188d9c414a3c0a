"""The joint torques and each muscle's fitness read from a state of either muscle model (compiled: the env's rows and
the MPC's closed loop read them per step)."""

from __future__ import annotations

from numba import njit

from fes_gym.model import layout as L
from fes_gym.model.muscles.ding import equations as DS  # Ding's per-muscle state slots
from fes_gym.model.muscles.ding import kernel as D
from fes_gym.model.muscles.ding import params as DP  # Ding's per-muscle parameter slots


@njit(cache=True)
def ding_torques_fitness(x, p):
    """A Ding leg's torques (N m: each muscle's pull on the joint times its moment arm) and each muscle's capacity
    left, A / A_rest (the trajectory's mu_q, mu_h, as ``simulate`` reports them), in state x (parameters p)."""
    f_q, f_h = D.joint_forces(x, p)
    return (f_q * p[L.QUAD + L.ARM], f_h * p[L.HAM + L.ARM], x[D.Q + DS.A] / p[D.DQ + DP.A_SCALE],
            x[D.H + DS.A] / p[D.DH + DP.A_SCALE])


@njit(cache=True)
def torques_fitness(x, p, ding):
    """The torques (N m) and each muscle's fitness (``trajectory()``'s tq, th, mu_q, mu_h) in state x of a leg whose
    muscles follow Ding's model (``ding``) or Huxley's."""
    if ding:
        return ding_torques_fitness(x, p)
    return x[L.FC_Q] * p[L.QUAD + L.ARM], x[L.FC_H] * p[L.HAM + L.ARM], x[L.MU_Q], x[L.MU_H]
