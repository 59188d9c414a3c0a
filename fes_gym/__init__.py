"""KneeFES: the FES-driven knee of Benoussaad et al. 2015, its optimal stimulation, and KneeFES-v0."""

from gymnasium.envs.registration import register, registry

from fes_gym.model import PW_SAFETY_LIMIT_US, FatigueParams, LegParams, MuscleParams
from fes_gym.subjects import SUBJECTS, load_subject

ENV_ID = "KneeFES-v0"  # the environment's one name: every gym.make and config reads it from here
# Registered by entry-point string so that `import fes_gym` stays light and does not import the
# simulator (which `python -m fes_gym.simulate` must run as __main__).
if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="fes_gym.envs.knee_fes:KneeFESEnv", max_episode_steps=480)

__all__ = ["ENV_ID", "FatigueParams", "LegParams", "MuscleParams", "PW_SAFETY_LIMIT_US", "SUBJECTS", "load_subject"]
__version__ = "0.1.0"
