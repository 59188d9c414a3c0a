"""The paper's criteria (Eqs. 15-17, 19) and the reference trajectories of SPEC 4, used everywhere.

Integrals are trapezoidal over the sample grid; t_end is the span of that grid. The criteria of one trajectory are
floats; given rows of trajectories (..., n) on one grid t_s (n,), they are arrays, one value per row.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.integrate import trapezoid

REPETITIVE_AMPLITUDE_DEG = {"S9R": 25.0}  # SPEC 4: S9R's first-identified quadriceps cannot lift 40 deg
DEFAULT_REPETITIVE_AMPLITUDE_DEG = 40.0


def _scalar_or_rows(value):
    """A float for one trajectory, the array of per-row values for several."""
    return float(value) if np.ndim(value) == 0 else value


def _mean_over_time(t_s, values):
    t = np.asarray(t_s, float)
    return _scalar_or_rows(trapezoid(values, t, axis=-1) / (t[-1] - t[0]))


def e_art(t_s, tq_nm, th_nm, dtheta_rad_s) -> float | np.ndarray:
    """Eq. 15: mean |(Fh r2 - Fq r1) theta'| over the movement, in W (theta' in rad/s)."""
    power = np.abs((np.asarray(th_nm) - np.asarray(tq_nm)) * np.asarray(dtheta_rad_s))
    return _mean_over_time(t_s, power)


def e_mus(t_s, alpha_q, alpha_h=None) -> float | np.ndarray:
    """Eq. 16: mean of alpha_q^2 + alpha_h^2 over the movement (dimensionless)."""
    a_q = np.asarray(alpha_q, float)
    a_h = np.zeros_like(a_q) if alpha_h is None else np.asarray(alpha_h, float)
    return _mean_over_time(t_s, a_q**2 + a_h**2)


@njit(cache=True)
def r_co_now(tq_nm: float, th_nm: float) -> float:
    """Eq. 17 at one instant, for the environments' per-step reward (compiled: the vector env calls it from
    its own kernel); the same rate as ``r_co``, a negative torque taken as 0."""
    tq, th = max(tq_nm, 0.0), max(th_nm, 0.0)
    total = tq + th
    return 1.0 - abs(th - tq) / total if total > 0.0 else 0.0


def r_co(tq_nm, th_nm) -> np.ndarray:
    """Eq. 17: co-contraction rate 1 - |Th - Tq| / (Th + Tq), 0 where Tq + Th = 0 (SPEC 4); in [0, 1].

    A muscle only pulls: a slightly negative torque is the fast integrator's undershoot of a force decaying
    to 0 (RK4 at 10 ms; within SPEC 5's 1 N of the reference, yet up to -7 N at Fcm 5000 N), taken as 0, so
    that no rate falls below 0 (a negative torque would make |Th - Tq| exceed Th + Tq)."""
    tq = np.maximum(np.asarray(tq_nm, float), 0.0)
    th = np.maximum(np.asarray(th_nm, float), 0.0)
    total = th + tq
    out = np.zeros_like(total)
    nz = total > 0
    out[nz] = 1.0 - np.abs(th[nz] - tq[nz]) / total[nz]
    return out


def mean_r_co(t_s, tq_nm, th_nm) -> float | np.ndarray:
    """Time average of Eq. 17 over the movement."""
    return _mean_over_time(t_s, r_co(tq_nm, th_nm))


def torque_weighted_r_co(t_s, tq_nm, th_nm) -> float:
    """Eq. 17 averaged with weight Tq + Th: the share of the muscle torque that opposes the other muscle,
    integral of 2 min(Tq, Th) over integral of (Tq + Th) (0 without torque). Unlike the time average it
    gives no weight to instants where both torques are tiny."""
    tq, th = np.maximum(np.asarray(tq_nm, float), 0.0), np.maximum(np.asarray(th_nm, float), 0.0)  # as r_co
    total = trapezoid(tq + th, np.asarray(t_s, float))
    return float(trapezoid(r_co(tq, th) * (tq + th), np.asarray(t_s, float)) / total) if total > 0 else 0.0


def nrmsd(measured, reference) -> float | np.ndarray:
    """Eq. 19: RMS error normalised by the range of the reference, in %."""
    m = np.asarray(measured, float)
    ref = np.asarray(reference, float)
    span = np.abs(ref.max(axis=-1) - ref.min(axis=-1))
    if np.any(span == 0):
        raise ValueError("NRMSD is undefined for a constant reference")
    return _scalar_or_rows(np.sqrt(np.mean((m - ref) ** 2, axis=-1)) / span * 100.0)


def quintic(t_s, t_start_s: float, t_end_s: float, start_deg: float, end_deg: float) -> np.ndarray:
    """Fifth-order polynomial from start to end with zero boundary velocity and acceleration,
    held at its end values outside [t_start, t_end]."""
    tau = np.clip((np.asarray(t_s, float) - t_start_s) / (t_end_s - t_start_s), 0.0, 1.0)
    return start_deg + (end_deg - start_deg) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)


def quintic_reference(t_s, start_deg: float = 90.0, end_deg: float = 30.0, t_end_s: float = 5.0) -> np.ndarray:
    """SPEC 4 complete-system reference: rest 90 deg to 30 deg in 5 s."""
    return quintic(t_s, 0.0, t_end_s, start_deg, end_deg)


def repetitive_amplitude_deg(subject: str) -> float:
    return REPETITIVE_AMPLITUDE_DEG.get(subject, DEFAULT_REPETITIVE_AMPLITUDE_DEG)


REPETITIVE_CYCLE_S = 8.0
REPETITIVE_CYCLES = 3


def repetitive_reference(t_s, amplitude_deg: float = DEFAULT_REPETITIVE_AMPLITUDE_DEG,
                         rest_deg: float = 90.0, cycles: int = REPETITIVE_CYCLES) -> np.ndarray:
    """SPEC 4 reduced-system reference: per 8 s cycle, 1 s at rest, 3 s quintic to rest - A, 2 s hold,
    2 s quintic back; ``cycles`` cycles, then rest."""
    t = np.asarray(t_s, float)
    tc = np.mod(t, REPETITIVE_CYCLE_S)
    up = quintic(tc, 1.0, 4.0, rest_deg, rest_deg - amplitude_deg)
    down = quintic(tc, 6.0, 8.0, rest_deg - amplitude_deg, rest_deg)
    ref = np.where(tc < 6.0, up, down)
    return np.where(t < cycles * REPETITIVE_CYCLE_S, ref, rest_deg)
