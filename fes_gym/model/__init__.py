"""Pure physics of the knee-FES model (no Gymnasium, no I/O)."""

from fes_gym.model.params import (
    FCM_RANGE_N,
    FREQUENCY_RANGE_HZ,
    MASS_RANGE_KG,
    PW_RECORDED_LIMIT_US,
    PW_SAFETY_LIMIT_US,
    PW_SCALE_US,
    FatigueParams,
    LegParams,
    MuscleParams,
    anthropometric_leg,
)

__all__ = ["FCM_RANGE_N", "FREQUENCY_RANGE_HZ", "MASS_RANGE_KG",
           "PW_RECORDED_LIMIT_US", "PW_SAFETY_LIMIT_US", "PW_SCALE_US", "FatigueParams",
           "LegParams", "MuscleParams", "anthropometric_leg"]
