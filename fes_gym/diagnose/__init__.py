"""Mismatch diagnosis: where a recording departs from the model and which physics is missing (SPEC §6).

``python -m fes_gym.diagnose RECORDING.csv --subject S6L --out DIR`` writes SPEC §6's diagnosis.json
with diagnosis.md and diagnosis.png; ``python -m lab.diagnose.benchmark`` proves it on recordings
with concealed effects made by ``fes_gym.diagnose.generator`` (which the diagnosis never imports).
The effects it knows are the registry ``fes_gym.diagnose.effects.CANDIDATES``.
"""

from fes_gym.diagnose.core import diagnose
from fes_gym.diagnose.effects import CANDIDATES, EFFECTS
from fes_gym.diagnose.results import Diagnosis

__all__ = ["CANDIDATES", "EFFECTS", "Diagnosis", "diagnose"]
