"""KneeFES: the FES-driven knee of Benoussaad et al. 2015, its optimal stimulation, and KneeFES-v0."""

from fes_gym.model import FatigueParams, LegParams, MuscleParams, PW_SAFETY_LIMIT_US
from fes_gym.subjects import SUBJECTS, load_subject

__all__ = ["FatigueParams", "LegParams", "MuscleParams", "PW_SAFETY_LIMIT_US", "SUBJECTS", "load_subject"]
__version__ = "0.1.0"
