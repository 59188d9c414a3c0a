"""The paper's muscle (Benoussaad et al. 2015, Eqs. 1, 3-9, as SPEC 2 fixes it) behind the seam.

Its parameters are the leg's ``quadriceps`` and ``hamstrings`` (``fes_gym.model.params.MuscleParams``), its state
and kernels ``fes_gym.model.layout`` and ``fes_gym.kernels``: the simulator's tuned paths (fast, reference, step,
batch, vector), which every other part of the project (synthesis, diagnosis effects) reads.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numba import njit

from fes_gym.kernels import N_WORK, rk4_hold_rows
from fes_gym.model.equations import recruitment
from fes_gym.model.layout import ARM, FC_H, FC_Q, HAM, MU_H, MU_Q, N_STATE, QUAD
from fes_gym.model.muscles.base import MuscleModel
from fes_gym.model.params import FCM_RANGE_N


@njit(cache=True)
def huxley_torques_fitness(x, p):
    """``HuxleyModel.torques_fitness``, compiled (the env's rows call it)."""
    return x[FC_Q] * p[QUAD + ARM], x[FC_H] * p[HAM + ARM], x[MU_Q], x[MU_H]


class HuxleyModel(MuscleModel):
    name = "huxley"
    citation = "Benoussaad et al. 2015 (Huxley-type, after Bestel-Sorine and El Makssoud), as SPEC 2 fixes it"
    state_names = ("kc", "fc_n", "epsc")
    file_keys = ()  # its parameters are the leg file's [quadriceps] and [hamstrings] keys (fes_gym.subjects)
    fitted = {
        "fcm_n": ("N", *FCM_RANGE_N),  # the leg file's range: what identify writes it can load
        "c2": ("1", 0.5, 80.0),
        "c3": ("fraction of pw_scale_us", 0.01, 2.0),
        "uc_per_s": ("1/s", 1.0, 100.0),
        "ur_per_s": ("1/s", 0.3, 60.0),
    }
    force_key = "fcm_n"
    threshold_key = "c3"
    threshold_grid = (0.3, 0.45, 0.6, 0.75, 0.9)  # recruitment inflexion, fraction of pw_scale_us
    slope_key = "c2"
    env_rows = "huxley"
    hold_rows = staticmethod(rk4_hold_rows)  # a numba function binds as a method otherwise

    def muscle_values(self, leg, muscle: str) -> dict[str, float]:
        mus = getattr(leg, muscle)
        return {k: float(getattr(mus, k)) for k in self.fitted}

    def with_muscle_values(self, leg, muscle: str, changes: dict[str, float]):
        return replace(leg, **{muscle: replace(getattr(leg, muscle), **changes)})

    def moved_curve(self, leg, values: dict[str, float], shift_us: float, steepness: float) -> dict[str, float]:
        # Eq. 3: c3 is the inflexion (a fraction of pw_scale_us), c2 the slope there
        return {**values, "c3": values["c3"] + shift_us / leg.pw_scale_us, "c2": values["c2"] * steepness}

    def default_params(self, leg) -> None:
        return None

    def activation(self, leg, muscle: str, pw_us: float) -> float:
        return float(recruitment(pw_us, leg.to_array(), QUAD if muscle == "quadriceps" else HAM))

    def torques_fitness(self, x: np.ndarray, p: np.ndarray) -> tuple[float, float, float, float]:
        return huxley_torques_fitness(x, p)

    def hold_rows_scratch(self, n_rows: int) -> tuple[np.ndarray, ...]:
        return (np.empty((n_rows, N_WORK, N_STATE)),)  # rk4_hold_rows' RK4 stages per row


HUXLEY = HuxleyModel()
