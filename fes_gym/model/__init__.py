"""Pure physics of the knee-FES model (no Gymnasium, no I/O)."""

from fes_gym.model.params import (
    PW_SAFETY_LIMIT_US, FatigueParams, LegParams, MuscleParams, anthropometric_leg,
)

__all__ = ["PW_SAFETY_LIMIT_US", "FatigueParams", "LegParams", "MuscleParams", "anthropometric_leg"]
