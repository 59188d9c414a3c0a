"""The diagnosis' vocabulary (SPEC §6): one ``Effect`` per module, listed once here.

Adding an effect is one module with its subclass of ``Effect`` plus one line below; the fit, the kernel
run, the report, the generator and the benchmark take it from ``CANDIDATES``.
"""

from fes_gym.diagnose.effects.base import (
    MEASUREMENT,
    PHYSICS,
    Effect,
    KernelInputs,
    TruthInputs,
)
from fes_gym.diagnose.effects.capacity import ForceCapacityShift
from fes_gym.diagnose.effects.capacity_hamstrings import HamstringsCapacityShift
from fes_gym.diagnose.effects.damping import JointDamping
from fes_gym.diagnose.effects.delay import ElectromechanicalDelay
from fes_gym.diagnose.effects.fatigue import Fatigue, Potentiation
from fes_gym.diagnose.effects.low_threshold_fatigue import LowThresholdFatigue
from fes_gym.diagnose.effects.outliers import Outliers
from fes_gym.diagnose.effects.passive import PassiveStiffness
from fes_gym.diagnose.effects.recruitment import RecruitmentShift
from fes_gym.diagnose.effects.rest_offset import RestOffset
from fes_gym.diagnose.effects.sensor import SensorDrift, SensorOffset
from fes_gym.diagnose.effects.tonic import TonicExtension
from fes_gym.diagnose.effects.unstimulated import UnstimulatedMovement

CANDIDATES: dict[str, Effect] = {e.name: e for e in (
    ForceCapacityShift(), RecruitmentShift(), Fatigue(), Potentiation(), ElectromechanicalDelay(),
    PassiveStiffness(), JointDamping(), HamstringsCapacityShift(), SensorOffset(), SensorDrift(), Outliers(),
    UnstimulatedMovement(),  # after Outliers: a spike is no movement
    RestOffset(),  # after both: the opening rest read clean
    LowThresholdFatigue(), TonicExtension(),
)}
EFFECTS = ("none", *dict.fromkeys(e.effect for e in CANDIDATES.values()))
# fatigue and potentiation both act on the same fitness state: never fitted together
EXCLUSIVE = {frozenset(("fatigue", "potentiation"))}
# effects that one recording may not tell apart, the one named first when it cannot, and why
ALIKE = {frozenset(("force_capacity_shift", "recruitment_shift")): (
    "force_capacity_shift", "at one PW level a capacity change and a recruitment change look alike"),
    frozenset(("fatigue", "low_threshold_fatigue")): (
    "fatigue", "at one PW level a threshold rising with the stimulation and a capacity falling with it look alike")}

__all__ = ["CANDIDATES", "EFFECTS", "EXCLUSIVE", "ALIKE", "MEASUREMENT", "PHYSICS", "Effect", "KernelInputs",
           "TruthInputs"]
