"""Muscle models behind one seam (``base.MuscleModel``): the paper's Huxley muscle (SPEC 2) and Ding's.

A leg's ``muscle_model`` is None for Huxley (its muscles are the leg's ``quadriceps`` and ``hamstrings``) or
a model's parameters (``ding.DingParams``). ``MUSCLE_MODELS`` is the table of names a command takes
(``--muscle-model``); adding a model is one package here and its entry (a model with a state layout of its own
also needs its rows in ``fes_gym.envs.step_rows``: ``base.MuscleModel.env_rows``).
"""

from __future__ import annotations

from dataclasses import replace

from fes_gym.model.muscles.base import CompiledMuscleModel, MuscleModel
from fes_gym.model.muscles.ding import DING, DingMuscle, DingParams, ding_params_for  # noqa: F401  (re-exported)
from fes_gym.model.muscles.huxley import HUXLEY

MUSCLE_MODELS: dict[str, MuscleModel] = {"huxley": HUXLEY, "ding": DING}

__all__ = ["DING", "HUXLEY", "MUSCLE_MODELS", "CompiledMuscleModel", "DingMuscle", "DingParams", "MuscleModel",
           "muscle_model_named", "muscle_model_of", "with_muscle_model"]


def muscle_model_named(name: str) -> MuscleModel:
    """The model of that name; ValueError naming the ones there are."""
    try:
        return MUSCLE_MODELS[name]
    except KeyError:
        raise ValueError(f"unknown muscle model {name!r}: give one of {', '.join(MUSCLE_MODELS)}") from None


def muscle_model_of(leg) -> MuscleModel:
    """The model a leg's muscles follow."""
    return HUXLEY if leg.muscle_model is None else MUSCLE_MODELS[leg.muscle_model.name]


def with_muscle_model(leg, name: str):
    """The leg with its muscles following model ``name``: the leg itself where they already do; the model's own
    plausible values for the leg's forces (``MuscleModel.default_params``: Ding's ``ding_params_for``) where it has
    none. PW_min becomes the new model's default threshold."""
    model = muscle_model_named(name)
    if muscle_model_of(leg) is model:
        return leg
    return replace(leg, muscle_model=model.default_params(leg), pw_min_us=None)
