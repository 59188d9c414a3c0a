"""What identification fits: the parameters, their units and bounds, and the fit's constants (SPEC 7)."""

from __future__ import annotations

from fes_gym.model import LegParams
from fes_gym.model.muscles import HUXLEY, MuscleModel, muscle_model_of

MUSCLES = ("quadriceps", "hamstrings")


MIN_SWING_DEG = 5.0  # a free swing this large shows the joint (smaller ones swing stiffer: 1.2-1.6 Hz on one real


# knee where its large ones swing at 0.96 Hz), and at least MIN_SWINGS of them identify it (plausible values)
MIN_SWINGS = 2


# name -> (unit, lower bound, upper bound); muscle names are prefixed "quadriceps." / "hamstrings."
JOINT_PARAMETERS = {
    "inertia_kgm2": ("kg m^2", 1e-3, 5.0),
    "static_torque_nm": ("N m", 0.05, 100.0),
    "viscosity_nms": ("N m s/rad", 0.0, 20.0),
    "sensor_offset_deg": ("deg", -30.0, 30.0),
}


# what every muscle model's muscle has besides its own (``MuscleModel.fitted``): the leg's (SPEC 3)
SHARED_MUSCLE_PARAMETERS = {
    "delay_s": ("s", 0.0, 0.25),
    "current_exponent": ("1", 0.0, 5.0),
}


def muscle_parameters(model: MuscleModel) -> dict[str, tuple[str, float, float]]:
    """A muscle's fitted parameters under a muscle model: name -> (unit, lower bound, upper bound)."""
    return {**model.fitted, **SHARED_MUSCLE_PARAMETERS}


def _parameter_table(model: MuscleModel) -> dict[str, tuple[str, float, float]]:
    return {**JOINT_PARAMETERS, **{f"{m}.{k}": v for m in MUSCLES for k, v in muscle_parameters(model).items()}}


MUSCLE_PARAMETERS = muscle_parameters(HUXLEY)


PARAMETERS = _parameter_table(HUXLEY)  # the paper's muscle (SPEC 2)


def parameters_for(leg: LegParams) -> dict[str, tuple[str, float, float]]:
    """What identification fits on a leg: ``PARAMETERS`` for the paper's muscle, else its muscle model's table."""
    model = muscle_model_of(leg)
    return PARAMETERS if model is HUXLEY else _parameter_table(model)


# parameters that may be 0, fitted as (value + c) / c: name -> c
ADDITIVE = {"sensor_offset_deg": 1.0, "quadriceps.delay_s": 0.02, "hamstrings.delay_s": 0.02}


CHARGE_EXPONENT = 1.0  # recruitment follows the charge per pulse (plausible value)


WHY_INERTIA = "the angle alone shows only the ratios of torques to inertia: J held at the template's value"


CORRELATION_REPORTED = 0.8


FORCE_GRID = (0.5, 1.0, 2.0)  # coarse start: factor on the template's force scale (``MuscleModel.force_key``)


FD_STEP = 1e-3  # forward-difference step in scaled parameters (all of order 1; the model is not smooth below)


# a fitted value this close to a bound (a fraction of the bound, or of an additive parameter's scale) is at it
BOUND_TOLERANCE = 1e-3


def at_bound(name: str, value: float, table: dict | None = None) -> tuple[float, float] | None:
    """The range the fit allows a parameter (``table``, default ``PARAMETERS``) when its value ends at one of its
    bounds (within BOUND_TOLERANCE of the bound, or of an additive parameter's scale), else None."""
    _, lo, hi = (PARAMETERS if table is None else table)[name]
    return (lo, hi) if any(abs(value - b) <= BOUND_TOLERANCE * max(abs(b), ADDITIVE.get(name, 0.0)) for b in (lo, hi)
                           ) else None
