"""Ding's muscle model behind the seam (``fes_gym.model.muscles.base``): Ding et al. 2003's force and fatigue, with
A depending on the pulse width as in Ding et al. 2007 (cocofest's ``DingModelPulseWidthFrequencyWithFatigue``).

Ding, J., Wexler, A. S., Binder-Macleod, S. A. (2003). Mathematical models for fatigue minimization during
functional electrical stimulation. J. Electromyogr. Kinesiol. 13(6), 575-588.
Ding, J., Chou, L. W., Kesar, T. M., et al. (2007). Mathematical model that predicts the force-intensity and
force-frequency relationships after spinal cord injuries. Muscle & Nerve 36(2), 214-222.

Ding's force is isometric as published; on the knee it is scaled by Hill-type force-length and force-velocity
curves (``equations``: De Groote et al. 2016, as cocofest pairs them), without which a full-PW quadriceps turns
the shank over the top.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fes_gym.model.layout import ARM, HAM, N_PARAMS, QUAD, THETA
from fes_gym.model.muscles.base import CompiledMuscleModel
from fes_gym.model.muscles.ding import kernel
from fes_gym.model.muscles.ding.equations import K_M, T1, A, pulse_width_factor
from fes_gym.model.muscles.ding.params import A_SCALE, MUSCLE_KEYS, DingMuscle, DingParams
from fes_gym.model.params import FatigueParams

__all__ = ["DING", "DingModel", "DingMuscle", "DingParams", "ding_params_for"]


def ding_params_for(leg) -> DingParams:
    """Ding's model for a leg that has none: the papers' muscle scaled to each of the leg's Fcm (plausible values,
    ``params`` docstring)."""
    return DingParams(quadriceps=DingMuscle().for_force(leg.quadriceps.fcm_n),
                      hamstrings=DingMuscle().for_force(leg.hamstrings.fcm_n))


class DingModel(CompiledMuscleModel):
    name = "ding"
    citation = "Ding et al. 2003 (force, fatigue) with A(PW) of Ding et al. 2007, as cocofest implements them"
    state_names = tuple(kernel.STATE_COLUMNS)
    file_keys = MUSCLE_KEYS
    fitted = {
        "a_scale_n_per_s": ("N/s", 100.0, 1e5),  # Fcm 5-5000 N at Ding's scale (248 N at 4920 N/s)
        "pd0_us": ("us", 0.0, 800.0),
        "pdt_us": ("us", 5.0, 2000.0),
        "tau1_s": ("s", 0.005, 1.0),
    }
    force_key = "a_scale_n_per_s"
    threshold_key = "pd0_us"
    threshold_grid = (40.0, 90.0, 140.0, 200.0, 270.0)  # PD0 (us)
    slope_key = "pdt_us"
    env_rows = "ding"
    hold_rows = staticmethod(kernel.rk4_hold_rows)  # a numba function binds as a method otherwise
    n_state = kernel.N_STATE
    n_rec = kernel.N_REC

    def muscle_values(self, leg, muscle: str) -> dict[str, float]:
        mus = getattr(leg.muscle_model, muscle)
        return {k: float(getattr(mus, k)) for k in self.fitted}

    def with_muscle_values(self, leg, muscle: str, changes: dict[str, float]):
        dp = leg.muscle_model
        return replace(leg, muscle_model=replace(dp, **{muscle: replace(getattr(dp, muscle), **changes)}))

    def moved_curve(self, leg, values: dict[str, float], shift_us: float, steepness: float) -> dict[str, float]:
        # A(PW) rises from PD0 over the width PDt (Ding 2007)
        return {**values, "pd0_us": values["pd0_us"] + shift_us, "pdt_us": values["pdt_us"] / steepness}

    def activation(self, leg, muscle: str, pw_us: float) -> float:
        offset = kernel.DQ if muscle == "quadriceps" else kernel.DH
        return float(pulse_width_factor(pw_us, self.params_array(leg, False), offset))

    def default_params(self, leg) -> DingParams:
        return ding_params_for(leg)

    def torques_fitness(self, x: np.ndarray, p: np.ndarray) -> tuple[float, float, float, float]:
        return kernel.torques_fitness(x, p)

    def max_step_s(self, leg) -> float:
        # RK4 at tauc / 4 (2.75 ms for the papers' 11 ms): within 0.03 deg of LSODA on full-PW bursts (tests);
        # at 10 ms, 2.6 deg
        return min(leg.muscle_model.quadriceps.tau_c_s, leg.muscle_model.hamstrings.tau_c_s) / 4.0

    def params_array(self, leg, fatigue_on: bool) -> np.ndarray:
        p = np.zeros(kernel.N_PARAMS_DING)
        # the joint block, the moment arms, f and the fatigue switch: the leg's own (Huxley layout)
        p[:N_PARAMS] = leg.to_array(FatigueParams() if fatigue_on else None)
        leg.muscle_model.quadriceps.write(p, kernel.DQ)
        leg.muscle_model.hamstrings.write(p, kernel.DH)
        return p

    def initial_x(self, leg, theta_rad: float) -> np.ndarray:
        x = np.zeros(kernel.N_STATE)
        x[THETA] = theta_rad
        for k, mus in ((kernel.Q, leg.muscle_model.quadriceps), (kernel.H, leg.muscle_model.hamstrings)):
            x[k + A] = mus.a_scale_n_per_s
            x[k + T1] = mus.tau1_s
            x[k + K_M] = mus.km
        return x

    def run(self, x, since_s, alpha, grid, pw_q, pw_h, p, method: str, rtol: float, atol: float) -> np.ndarray:
        if method == "reference":
            return kernel.reference_run(x, since_s, alpha, grid, pw_q, pw_h, p, rtol, atol)
        rec = np.empty((grid.sample_ns.size, kernel.N_REC))
        kernel.rk4_run(x, since_s, alpha, grid.t_s, grid.h_s, grid.pulse_t_s, pw_q, pw_h, p, grid.rec_at, rec)
        return rec

    def trajectory(self, rec: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        q, h = kernel.Q, kernel.H
        pull_q, pull_h = rec[..., kernel.N_STATE + 2], rec[..., kernel.N_STATE + 3]
        states = {f"{name}_{m}": np.ascontiguousarray(rec[..., k + col])
                  for m, k in (("q", q), ("h", h)) for name, col in kernel.STATE_COLUMNS.items()}
        return {"theta_deg": np.degrees(rec[..., THETA]), "dtheta_deg_s": np.degrees(rec[..., 1]),
                "fq_n": pull_q.copy(), "fh_n": pull_h.copy(), "tq_nm": pull_q * p[QUAD + ARM],
                "th_nm": pull_h * p[HAM + ARM],
                "alpha_q": rec[..., kernel.N_STATE].copy(), "alpha_h": rec[..., kernel.N_STATE + 1].copy(),
                # the capacity left: A against its rest value (the fitness of SPEC 2's model)
                "mu_q": rec[..., q + A] / p[kernel.DQ + A_SCALE], "mu_h": rec[..., h + A] / p[kernel.DH + A_SCALE],
                "states": states}


DING = DingModel()
