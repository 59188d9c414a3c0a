"""KneeFES: the FES-driven knee of Benoussaad et al. 2015, its optimal stimulation, and KneeFES-v0.

The main verbs are here: ``load_subject`` (a leg), ``simulate`` / ``simulate_batch`` / ``Stepper`` (the
simulator, ``fes_gym.simulator``), ``read_protocol`` / ``write_protocol`` (SPEC 5 files) and
``KneeFESEnv`` (also ``gymnasium.make(ENV_ID)``). ``python -m fes_gym.simulate`` is the simulator's
command line; importing that module rebinds ``fes_gym.simulate`` to it, so library code never does.
"""

from gymnasium.envs.registration import register, registry

from fes_gym.grid import Grid, make_grid
from fes_gym.io import read_protocol, write_protocol
from fes_gym.model import PW_SAFETY_LIMIT_US, FatigueParams, LegParams, MuscleParams
from fes_gym.simulator import BatchResult, SimResult, SimState, Stepper, initial_state, simulate, simulate_batch
from fes_gym.subjects import SUBJECTS, load_subject

ENV_ID = "KneeFES-v0"  # the environment's one name: every gym.make and config reads it from here
# the single env, and the native vector env of fes_gym.envs.vector for gymnasium.make_vec
if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="fes_gym.envs.knee_fes:KneeFESEnv", max_episode_steps=480,
             vector_entry_point="fes_gym.envs.vector:KneeFESVectorEnv")


def __getattr__(name: str):
    # the environment module imports this package (ENV_ID): loaded on first use, not at import
    if name == "KneeFESEnv":
        from fes_gym.envs.knee_fes import KneeFESEnv

        return KneeFESEnv
    raise AttributeError(f"module 'fes_gym' has no attribute {name!r}")


__all__ = ["ENV_ID", "BatchResult", "FatigueParams", "Grid", "KneeFESEnv", "LegParams", "MuscleParams",
           "PW_SAFETY_LIMIT_US", "SUBJECTS", "SimResult", "SimState", "Stepper", "initial_state", "load_subject",
           "make_grid", "read_protocol", "simulate", "simulate_batch", "write_protocol"]
__version__ = "0.1.0"
