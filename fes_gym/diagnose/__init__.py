"""Mismatch diagnosis (issue 5): where a recording departs from the model and which physics is missing.

``python -m fes_gym.diagnose RECORDING.csv --subject S6L --out DIR`` writes SPEC 6's diagnosis.json
with diagnosis.md and diagnosis.png; ``python -m fes_gym.diagnose.benchmark`` proves it on recordings
with concealed effects made by ``fes_gym.diagnose.generator`` (which the diagnosis never imports).
"""

from fes_gym.diagnose.core import Diagnosis, diagnose
from fes_gym.diagnose.models import CANDIDATES, EFFECTS

__all__ = ["CANDIDATES", "EFFECTS", "Diagnosis", "diagnose"]
