"""A real knee-FES session end to end (``python -m fes_gym.realdata FOLDER --out DIR``): see ``session``."""

from fes_gym.realdata.session import MODELS, Model, TrialResult, main, run_session

__all__ = ["MODELS", "Model", "TrialResult", "main", "run_session"]
