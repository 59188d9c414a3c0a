"""Gymnasium environments of fes_gym. ``KneeFES-v0`` is registered by ``import fes_gym`` (by entry-point
string, so the simulator is imported only when the environment is made)."""

from fes_gym import ENV_ID
from fes_gym.envs.knee_fes import KneeFESEnv

__all__ = ["ENV_ID", "KneeFESEnv"]
