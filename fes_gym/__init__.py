"""KneeFES: the FES-driven knee of Benoussaad et al. 2015, its optimal stimulation, and KneeFES-v0.

The main verbs are here: ``load_subject`` (a leg), ``simulate`` / ``simulate_batch`` / ``Stepper`` (the
simulator, ``fes_gym.simulator``), ``read_protocol`` / ``write_protocol`` (SPEC 5 files) and
``KneeFESEnv`` (also ``gymnasium.make(ENV_ID)``). They are loaded on first use, so that importing the
package (``kneefes --help``, ``gym.make``'s registry) costs no compilation. The commands are ``kneefes
<subcommand>`` (``fes_gym.cli.main``); ``python -m fes_gym.simulate`` is an alias kept for scripts.
"""

import importlib

from gymnasium.envs.registration import register, registry

ENV_ID = "KneeFES-v0"  # the environment's one name: every gym.make and config reads it from here
# the single env, and the native vector env of fes_gym.envs.vector for gymnasium.make_vec; no step limit here:
# the env ends its episode when its task's reference ends, at any control rate
if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="fes_gym.envs.knee_fes:KneeFESEnv",
             vector_entry_point="fes_gym.envs.vector:KneeFESVectorEnv")

_LAZY = {  # public name -> the module that defines it
    "Grid": "fes_gym.grid", "make_grid": "fes_gym.grid",
    "read_protocol": "fes_gym.io", "write_protocol": "fes_gym.io",
    "PW_SAFETY_LIMIT_US": "fes_gym.model", "FatigueParams": "fes_gym.model", "LegParams": "fes_gym.model",
    "MuscleParams": "fes_gym.model",
    "BatchResult": "fes_gym.simulator", "SimResult": "fes_gym.simulator", "SimState": "fes_gym.simulator",
    "Stepper": "fes_gym.simulator", "initial_state": "fes_gym.simulator", "simulate": "fes_gym.simulator",
    "simulate_batch": "fes_gym.simulator",
    "SUBJECTS": "fes_gym.subjects", "load_subject": "fes_gym.subjects",
    "KneeFESEnv": "fes_gym.envs.knee_fes",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fes_gym' has no attribute {name!r}")


__all__ = ["ENV_ID", *sorted(_LAZY)]
__version__ = "0.1.0"
