"""The seam between the knee and its muscles: what a muscle model tells the simulator, the leg files and
identification (cocofest's ``FesModel`` in spirit: one class per model, its states, parameters and what may be fitted).

Both muscles of a leg follow one model. The knee (Eq. 2 of the paper, its joint block and the moment arms), the
pulse schedule (SPEC 1: pulses at k/f, PW 0 not delivered), the electromechanical delays, the stimulation
current's charge factor and the sensor's zero are the leg's, whatever its muscles.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class MuscleModel(ABC):
    """A muscle model: its name, what it is, its per-muscle states and leg-file keys, what identification fits, and
    its compiled pieces for the envs (its row layout, its batch step, its torques-and-fitness readout)."""

    name: str
    citation: str
    state_names: tuple[str, ...]  # per muscle, in state order
    file_keys: tuple[str, ...]  # the keys of its own per-muscle leg-file tables, [<name>.quadriceps] and so on
    # per-muscle parameters identification may fit: key -> (unit, lower, upper)
    fitted: dict[str, tuple[str, float, float]]
    force_key: str  # the fitted key that scales the muscle's force (a capacity factor multiplies it)
    threshold_key: str  # the fitted key that sets where force begins with the pulse width
    threshold_grid: tuple[float, ...]  # values of threshold_key an identification's coarse start tries
    slope_key: str  # the fitted key that sets how fast recruitment rises with the pulse width past the threshold
    # the env's row layout of its state (``fes_gym.envs.step_rows.ROW_LAYOUTS``), a model with another model's state
    # slots may name that model's; None: no env
    env_rows: str | None = None
    # the vector env's control interval of all rows, compiled: ``fes_gym.kernels.rk4_hold_rows``'s arguments up to
    # its pulse buffers, then ``hold_rows_scratch``'s arrays; None: no native vector env (Gymnasium's sync one runs)
    hold_rows = None

    # a model is a stateless singleton of ``MUSCLE_MODELS``, compared by identity: a copied or pickled env, leg or
    # stepper keeps the one object
    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __reduce__(self):
        return _registered, (self.name,)

    @abstractmethod
    def muscle_values(self, leg, muscle: str) -> dict[str, float]:
        """The muscle's values of ``fitted``."""

    @abstractmethod
    def with_muscle_values(self, leg, muscle: str, changes: dict[str, float]):
        """The leg with the muscle's fitted values changed."""

    @abstractmethod
    def moved_curve(self, leg, values: dict[str, float], shift_us: float, steepness: float) -> dict[str, float]:
        """A muscle's ``fitted`` values with its PW-to-recruitment curve moved by shift_us toward longer pulses and
        its rise steeper by the factor ``steepness`` (a session's threshold that rises and steepens)."""

    @abstractmethod
    def default_params(self, leg):
        """The model's parameters for a leg whose muscles follow another model (its ``LegParams.muscle_model``):
        plausible values for the leg's forces; None for the paper's Huxley muscles, which are the leg's own."""

    @abstractmethod
    def activation(self, leg, muscle: str, pw_us: float) -> float:
        """The share of the muscle's force a pulse of pw_us brings into play (0-1): Eq. 3's recruitment for Huxley."""

    @abstractmethod
    def torques_fitness(self, x: np.ndarray, p: np.ndarray) -> tuple[float, float, float, float]:
        """The torques (N m) and each muscle's fitness (``simulate``'s tq, th, mu_q, mu_h) in state x (parameters p),
        as the env's rows read them."""

    def hold_rows_scratch(self, n_rows: int) -> tuple[np.ndarray, ...]:
        """The scratch arrays ``hold_rows`` takes after the pulse buffers, for n_rows rows."""
        return ()


class CompiledMuscleModel(MuscleModel):
    """A model the generic simulator path integrates: its own state vector, kernel and recorded columns."""

    n_state: int
    n_rec: int

    @abstractmethod
    def max_step_s(self, leg) -> float:
        """The longest integration step (s) its kernel is accurate at on this leg."""

    @abstractmethod
    def params_array(self, leg, fatigue_on: bool) -> np.ndarray:
        """The flat float64 parameter vector its kernel reads."""

    @abstractmethod
    def initial_x(self, leg, theta_rad: float) -> np.ndarray:
        """The state at rest at the angle theta_rad: still, no force, rested."""

    @abstractmethod
    def run(self, x, since_s, alpha, grid, pw_q, pw_h, p, method: str, rtol: float, atol: float) -> np.ndarray:
        """Integrate a grid from (x, since_s, alpha), advanced in place; the recorded rows (n_samples, n_rec)."""

    @abstractmethod
    def trajectory(self, rec: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """``BatchResult``'s fields but t_s (SPEC units) from recorded rows, and ``"states"``: the named states."""


def _registered(name: str) -> MuscleModel:
    """The registered model of that name (what a pickled model becomes again)."""
    from fes_gym.model.muscles import MUSCLE_MODELS  # the registry imports this module
    return MUSCLE_MODELS[name]
