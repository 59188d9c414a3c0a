"""The parameters of Ding's muscle model (``fes_gym.model.muscles.ding``), per muscle, and their flat form.

Values from the papers as cocofest (pyomeca/cocofest) carries them: force and calcium from Ding et al. 2007
(``DingModelPulseWidthFrequency``: A_scale, PD0, PDt, tau1, tau2, Km, tauc; R0 = Km + 1.04 from Ding 2003),
fatigue from Ding et al. 2003 (alpha_A, alpha_tau1, alpha_Km, tau_fat). They were measured on one force
transducer's quadriceps, whose largest force was 248 N; a leg's muscle is scaled to its own force
(``for_force``): A_scale by Fcm / 248 N and the fatigue rates driven by force by 248 N / Fcm, so that the
muscle tires at the same relative rate. That scaling, and the hamstrings taking the quadriceps' time course,
are plausible values, not the papers'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from fes_gym.model.params import THRESHOLD_RECRUITMENT

DING_REFERENCE_FORCE_N = 248.0  # Ding 2007's largest force (100 Hz, 600 us), which A_scale below produces

# Per-muscle block of the flat vector, after the Huxley layout's N_PARAMS (whose joint block the knee shares).
A_SCALE = 0  # A_scale (N/s), the force scale at rest
PD0 = 1  # PD0 (us): no force below this pulse width
PDT = 2  # PDt (us): how fast force grows with the pulse width above PD0
TAU_C = 3  # tauc (s): Ca2+-troponin time constant
R0 = 4  # R0: enhancement of CN by a following pulse (Km + 1.04)
TAU1 = 5  # tau1 (s) at rest: force decline without cross-bridges
TAU2 = 6  # tau2 (s): force decline with cross-bridges
KM = 7  # Km at rest: CN's sensitivity
ALPHA_A = 8  # alpha_A (1/s^2): A's fall per N of force
ALPHA_TAU1 = 9  # alpha_tau1 (1/N): tau1's rise per N of force
ALPHA_KM = 10  # alpha_Km (1/(s N)): Km's rise per N of force
TAU_FAT = 11  # tau_fat (s): recovery of A, tau1, Km toward rest
SIZE = 12


@dataclass(frozen=True)
class DingMuscle:
    """One muscle of Ding's model (units in each name; the papers' values, A_scale for 248 N)."""

    a_scale_n_per_s: float = 4920.0
    pd0_us: float = 131.405
    pdt_us: float = 194.138
    tau_c_s: float = 0.011
    r0_km_offset: float = 1.04
    tau1_s: float = 0.060601
    tau2_s: float = 0.001
    km: float = 0.137
    alpha_a_per_s2: float = -0.4
    alpha_tau1_per_n: float = 2.1e-5
    alpha_km_per_s_n: float = 1.9e-5
    tau_fat_s: float = 127.0

    def for_force(self, force_n: float) -> "DingMuscle":
        """The muscle scaled to a largest force of ``force_n`` (module docstring: plausible values)."""
        k = force_n / DING_REFERENCE_FORCE_N
        return replace(self, a_scale_n_per_s=self.a_scale_n_per_s * k, alpha_tau1_per_n=self.alpha_tau1_per_n / k,
                       alpha_km_per_s_n=self.alpha_km_per_s_n / k)

    def threshold_pw_us(self, fraction: float) -> float:
        """The PW (us) at which the pulse-width factor 1 - exp(-(PW - PD0)/PDt) reaches ``fraction``."""
        return self.pd0_us - self.pdt_us * math.log(1.0 - fraction)

    def write(self, p: np.ndarray, offset: int) -> None:
        p[offset + A_SCALE] = self.a_scale_n_per_s
        p[offset + PD0] = self.pd0_us
        p[offset + PDT] = self.pdt_us
        p[offset + TAU_C] = self.tau_c_s
        p[offset + R0] = self.km + self.r0_km_offset
        p[offset + TAU1] = self.tau1_s
        p[offset + TAU2] = self.tau2_s
        p[offset + KM] = self.km
        p[offset + ALPHA_A] = self.alpha_a_per_s2
        p[offset + ALPHA_TAU1] = self.alpha_tau1_per_n
        p[offset + ALPHA_KM] = self.alpha_km_per_s_n
        p[offset + TAU_FAT] = self.tau_fat_s


MUSCLE_KEYS = tuple(f.name for f in fields(DingMuscle))


@dataclass(frozen=True)
class DingParams:
    """Ding's model of both muscles: what a leg holds as ``LegParams.muscle_model`` (None: Huxley, SPEC 2)."""

    quadriceps: DingMuscle
    hamstrings: DingMuscle
    name: str = "ding"

    def default_pw_min_us(self) -> float:
        """The PW at which the pulse-width factor of either muscle reaches THRESHOLD_RECRUITMENT (the larger):
        about 141 us for the papers' PD0 and PDt (as Eq. 3's default for the Huxley muscle)."""
        return max(m.threshold_pw_us(THRESHOLD_RECRUITMENT) for m in (self.quadriceps, self.hamstrings))
