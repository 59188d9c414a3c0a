"""Typed parameter objects of a leg (SPEC 3) and their flat array form for the kernels.

Only the quadriceps Fcm (seed Table 2), body mass and height (Table 1), f and PW_max (Sect. 2.3.2)
come from the paper; every default below is one of SPEC 3's *documented plausible values*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from numbers import Real

import numpy as np

from fes_gym.errors import InputError
from fes_gym.model import layout as L
from fes_gym.model.equations import recruitment_inverse_pw_us
from fes_gym.model.limits import check_range

PW_SAFETY_LIMIT_US = 420.0  # SPEC 1: nothing the project outputs may command more
PW_RECORDED_LIMIT_US = 1000.0  # SPEC 1: the most a recording (another stimulator's delivery) may hold
PW_SCALE_US = 420.0  # SPEC 1: Eq. 3's default recruitment scale (the paper normalises by its PW_max)
FREQUENCY_RANGE_HZ = (10.0, 100.0)  # SPEC 1: stimulation frequencies a leg or recording may set
# A pulse that recruits less than this fraction of the fibres moves nothing in a real muscle (whose
# recruitment curve has a threshold, unlike Eq. 3): the default PW_min recruits it (plausible value).
THRESHOLD_RECRUITMENT = 0.05
# what a user may give as a quadriceps Fcm (N) or a body mass (kg): a paralysed to a very strong muscle, a child
# to a heavy adult (plausible bounds, not from the paper): outside them the model only produces nonsense
FCM_RANGE_N = (10.0, 5000.0)
MASS_RANGE_KG = (10.0, 300.0)
HEIGHT_RANGE_M = (0.5, 2.5)  # a body height (m), a child to a very tall adult (plausible bounds)
# Eq. 3's PW normalisation (us): below 10 us no stimulator's PW range, a value given in ms (plausible bounds)
PW_SCALE_RANGE_US = (10.0, PW_RECORDED_LIMIT_US)


def check_numbers(obj, what: str, positive: frozenset[str], nonnegative: frozenset[str] = frozenset()) -> None:
    """Every number of the dataclass ``obj`` finite, those named ``positive`` > 0 and ``nonnegative`` >= 0, however
    it was made (a file, ``replace``, the API): a NaN viscosity or a negative inertia simulated to NaN or a knee at
    856 deg, silently. Where no physics fixes a sign (a fit may explore it), only finite."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, Real):  # names, None (not given), nested parameters
            continue
        sign = " > 0" if f.name in positive else " >= 0" if f.name in nonnegative else ""
        if not math.isfinite(value) or (value <= 0 if f.name in positive else value < 0 if sign else False):
            raise InputError(f"{what}: {f.name} = {value!r}: must be a finite number{sign}")


# lengths, forces, rates and time constants that the equations divide by or that are no muscle at or below 0
_MUSCLE_POSITIVE = frozenset({"fcm_n", "lext_m", "lc0_m", "l0_m", "moment_arm_m", "kcm_per_fcm", "ks_n_per_m",
                              "uc_per_s", "ur_per_s", "tau_c_s", "tau_r_s", "b", "c1", "c2", "current_ma"})
_MUSCLE_NONNEGATIVE = frozenset({"delay_s", "current_exponent"})
_LEG_POSITIVE = frozenset({"mass_kg", "height_m", "inertia_kgm2", "theta0_rad", "pw_scale_us", "fcm_first_n",
                           "fcm_updated_n"})


@dataclass(frozen=True)
class MuscleParams:
    """One stimulated muscle group (Eqs. 1, 3-9). Lengths in m, rates in 1/s, forces in N."""

    fcm_n: float
    lext_m: float
    lc0_m: float
    l0_m: float
    moment_arm_m: float
    kcm_per_fcm: float = 10.0  # Kcm = kcm_per_fcm * Fcm / Lc0 (plausible value)
    ks_n_per_m: float = 2.0e4
    uc_per_s: float = 15.0
    ur_per_s: float = 3.0
    tau_c_s: float = 0.020
    tau_r_s: float = 0.010
    b: float = 0.5
    c1: float = 1.0
    c2: float = 8.0
    c3: float = 0.5
    # what an identification finds beyond the paper's muscle (SPEC 3; 0 / None: the paper's muscle)
    delay_s: float = 0.0  # electromechanical delay: the response follows each pulse this much later
    current_ma: float | None = None  # the stimulation current Eq. 3's curve refers to (None: not recorded)
    current_exponent: float = 1.0  # a pulse at I recruits like one of PW (I / current_ma)^exponent (1: the charge)

    def __post_init__(self):
        check_numbers(self, "muscle", _MUSCLE_POSITIVE, _MUSCLE_NONNEGATIVE)

    @property
    def kcm_n_per_m(self) -> float:
        return self.kcm_per_fcm * self.fcm_n / self.lc0_m

    def charge_factor(self, current_ma):
        """The factor (I / current_ma)^current_exponent by which a pulse at current I recruits like a longer
        one at the curve's own current (1 where either current is unknown); I may be an array (per pulse)."""
        if self.current_ma is None or current_ma is None:
            return 1.0
        return (np.asarray(current_ma, float) / self.current_ma) ** self.current_exponent

    def at_current(self, current_ma: float | None) -> "MuscleParams":
        """The muscle stimulated at one current: Eq. 3's curve moved by the charge factor f, exactly as
        c2 -> c2 f, c3 -> c3 / f (the same as PW -> PW f), and referring to that current from then on."""
        if not current_ma or self.current_ma is None or current_ma == self.current_ma:
            return self
        f = float(self.charge_factor(current_ma))
        return replace(self, c2=self.c2 * f, c3=self.c3 / f, current_ma=float(current_ma))


@dataclass(frozen=True)
class FatigueParams:
    """SPEC 2 fitness model: mu' = (mu_min - mu) a / T_fat + (1 - mu)(1 - a) / T_rec."""

    mu_min: float = 0.2
    t_fat_s: float = 30.0
    t_rec_s: float = 50.0


@dataclass(frozen=True)
class LegParams:
    """A quadriceps-hamstrings-shank unit. ``fcm`` says which quadriceps Fcm is in force.

    ``pw_max_us`` is the most this leg may be stimulated with (<= 420 us, SPEC 1); ``pw_scale_us`` is
    Eq. 3's normalisation of PW, a model parameter that a recording above 420 us can be fitted with.
    ``pw_min_us`` is the stimulation threshold: a pattern delivers each pulse at 0 (not at all) or at
    PW >= pw_min_us, never in between (default: the PW at which Eq. 3 recruits THRESHOLD_RECRUITMENT, or the muscle
    model's own threshold, ``muscle_model``)."""

    name: str
    mass_kg: float
    height_m: float
    inertia_kgm2: float
    viscosity_nms: float
    static_torque_nm: float
    theta0_rad: float
    pw_max_us: float
    frequency_hz: float
    quadriceps: MuscleParams
    hamstrings: MuscleParams
    fcm_first_n: float
    fcm_updated_n: float
    fcm: str = "first"
    pw_scale_us: float = PW_SCALE_US
    pw_min_us: float | None = None  # None: default_pw_min_us of the muscles, set at construction
    sensor_offset_deg: float = 0.0  # the angle sensor's zero: it reads the knee angle plus this (SPEC 3)
    # None: the muscles are the paper's Huxley muscles (quadriceps, hamstrings above); else another model's
    # parameters (``fes_gym.model.muscles``), the geometry, delays and currents still those above
    muscle_model: object = None
    source: str = ""
    notes: str = ""
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        # however the leg was made (a file, ``replace``, the API): SPEC 1's frequencies, a PW limit no recording
        # exceeds (above 420 us only for a recording's replay, the twin's)
        check_range(f"leg {self.name}: frequency_hz", self.frequency_hz, FREQUENCY_RANGE_HZ, "Hz", "SPEC 1")
        check_range(f"leg {self.name}: pw_max_us", self.pw_max_us, (0.0, PW_RECORDED_LIMIT_US), "us")
        check_range(f"leg {self.name}: theta0_rad", self.theta0_rad, (0.0, math.pi), "rad")  # 100 rad: 5730 deg
        check_range(f"leg {self.name}: pw_scale_us", self.pw_scale_us, PW_SCALE_RANGE_US, "us")
        if self.pw_min_us is None:
            object.__setattr__(self, "pw_min_us", default_pw_min_us(self.quadriceps, self.hamstrings, self.pw_scale_us)
                               if self.muscle_model is None else self.muscle_model.default_pw_min_us())
        check_numbers(self, f"leg {self.name}", _LEG_POSITIVE, frozenset({"pw_min_us"}))

    def with_fcm(self, fcm: str | float) -> "LegParams":
        """The same leg with the quadriceps Fcm of 'first', 'updated', or a value in N."""
        if fcm == "first":
            value, label = self.fcm_first_n, "first"
        elif fcm == "updated":
            value, label = self.fcm_updated_n, "updated"
        elif isinstance(fcm, Real) and not isinstance(fcm, bool) and math.isfinite(fcm) and fcm > 0:  # numpy's too
            value, label = float(fcm), f"{float(fcm):g} N"
        else:
            raise ValueError(f"fcm = {fcm!r}: must be 'first', 'updated' or a force in N")
        return replace(self, fcm=label, quadriceps=replace(self.quadriceps, fcm_n=value))

    @property
    def delays_s(self) -> dict[str, float]:
        return {"quadriceps": self.quadriceps.delay_s, "hamstrings": self.hamstrings.delay_s}

    def at_currents(self, currents_ma: dict[str, float | None]) -> "LegParams":
        """The leg stimulated at one current per muscle (``MuscleParams.at_current``; absent or None: unchanged)."""
        return replace(self, quadriceps=self.quadriceps.at_current(currents_ma.get("quadriceps")),
                       hamstrings=self.hamstrings.at_current(currents_ma.get("hamstrings")))

    def to_array(self, fatigue: FatigueParams | None = None) -> np.ndarray:
        """Flat float64 parameter vector in the layout of ``fes_gym.model.layout``."""
        p = np.zeros(L.N_PARAMS)
        fat = fatigue or FatigueParams()
        for off, m, sign in ((L.QUAD, self.quadriceps, 1.0), (L.HAM, self.hamstrings, -1.0)):
            p[off + L.FCM] = m.fcm_n
            p[off + L.KCM] = m.kcm_n_per_m
            p[off + L.LC0] = m.lc0_m
            p[off + L.L0] = m.l0_m
            p[off + L.LEXT] = m.lext_m
            p[off + L.ARM] = m.moment_arm_m
            p[off + L.SIGN] = sign
            p[off + L.KS] = m.ks_n_per_m
            p[off + L.UC] = m.uc_per_s
            p[off + L.UR] = m.ur_per_s
            p[off + L.TAU_C] = m.tau_c_s
            p[off + L.TAU_R] = m.tau_r_s
            p[off + L.B_FL] = m.b
            p[off + L.C1] = m.c1
            p[off + L.C2] = m.c2
            p[off + L.C3] = m.c3
            p[off + L.MU_MIN] = fat.mu_min
            p[off + L.T_FAT] = fat.t_fat_s
            p[off + L.T_REC] = fat.t_rec_s
        p[L.J] = self.inertia_kgm2
        p[L.B] = self.viscosity_nms
        p[L.K] = self.static_torque_nm
        p[L.THETA0] = self.theta0_rad
        p[L.PW_MAX] = self.pw_max_us
        p[L.FREQ] = self.frequency_hz
        p[L.FATIGUE_ON] = 1.0 if fatigue is not None else 0.0
        p[L.PW_SCALE] = self.pw_scale_us
        return p


def default_pw_min_us(quadriceps: MuscleParams, hamstrings: MuscleParams, pw_scale_us: float) -> float:
    """The PW at which Eq. 3 recruits THRESHOLD_RECRUITMENT of either muscle's fibres (the larger of the
    two): about 55.5 us for SPEC 3's c1 = 1, c2 = 8, c3 = 0.5 and a 420 us scale."""
    pws = []
    for m in (quadriceps, hamstrings):
        if m.c1 <= THRESHOLD_RECRUITMENT:
            raise ValueError(f"c1 = {m.c1:g} never recruits {THRESHOLD_RECRUITMENT:g}: give pw_min_us explicitly")
        pws.append(recruitment_inverse_pw_us(THRESHOLD_RECRUITMENT, m.c1, m.c2, m.c3, pw_scale_us))
    return max(0.0, *pws)


def anthropometric_leg(
    name: str,
    mass_kg: float,
    height_m: float,
    fcm_first_n: float,
    fcm_updated_n: float,
    *,
    hamstrings_fcm_n: float = 200.0,
    r1_m: float = 0.050,
    r2_m: float = 0.030,
    viscosity_nms: float = 0.5,
    theta0_deg: float = 90.0,
    pw_max_us: float = PW_SAFETY_LIMIT_US,
    pw_scale_us: float = PW_SCALE_US,
    pw_min_us: float | None = None,
    frequency_hz: float = 20.0,
    inertia_kgm2: float | None = None,
    static_torque_nm: float | None = None,
    quadriceps: dict | None = None,
    hamstrings: dict | None = None,
    source: str = "",
    notes: str = "",
) -> LegParams:
    """SPEC 3's formulas from body mass and height (shank-foot as one rigid body, de Leva-style fractions)."""
    m_kg = 0.057 * mass_kg
    ls_m = 0.246 * height_m
    lq_ext = 0.260 * height_m
    lh_ext = 0.250 * height_m
    quad = MuscleParams(
        fcm_n=fcm_first_n, lext_m=lq_ext, lc0_m=0.0533 * height_m,
        l0_m=lq_ext + r1_m * math.radians(50.0), moment_arm_m=r1_m,
    )
    ham = MuscleParams(
        fcm_n=hamstrings_fcm_n, lext_m=lh_ext, lc0_m=0.0592 * height_m,
        l0_m=lh_ext - r2_m * math.radians(45.0), moment_arm_m=r2_m,
    )
    quad = replace(quad, **(quadriceps or {}))
    ham = replace(ham, **(hamstrings or {}))
    return LegParams(
        name=name,
        mass_kg=mass_kg,
        height_m=height_m,
        inertia_kgm2=m_kg * (0.668 * ls_m) ** 2 if inertia_kgm2 is None else inertia_kgm2,
        viscosity_nms=viscosity_nms,
        static_torque_nm=m_kg * 9.81 * 0.6 * ls_m if static_torque_nm is None else static_torque_nm,
        theta0_rad=math.radians(theta0_deg),
        pw_max_us=pw_max_us,
        pw_scale_us=pw_scale_us,
        pw_min_us=pw_min_us,
        frequency_hz=frequency_hz,
        quadriceps=quad,
        hamstrings=ham,
        fcm_first_n=fcm_first_n,
        fcm_updated_n=fcm_updated_n,
        source=source,
        notes=notes,
    )

