"""What every diagnosis effect is: a fit (names, bounds, starts), its kernel inputs, its size and words,
and the generator's truth for it (SPEC §6).

An effect is one subclass of ``Effect`` in its own module of this package, listed once in
``fes_gym.diagnose.effects.CANDIDATES``. The fit, the kernel run, the report and the benchmark iterate
over that registry; none of them names an effect.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from fes_gym.model import FatigueParams, LegParams, MuscleParams
from fes_gym.model.passive import PASSIVE_LEN

if TYPE_CHECKING:
    from fes_gym.diagnose.results import Fit

PHYSICS = "physics"
BOUND_TOLERANCE = 0.01  # of a parameter's range (and of the bound): closer to a limit than this, the fit sits at it
MEASUREMENT = "measurement"  # SPEC §6: estimated and reported, never the physics left out
# SPEC §6: found on the recording, left out of every fit and reported, never the physics left out; not the sensor's
# either (the leg did move): a movement of the person's own
FLAGGED = "flagged"


def at_bound(names, lower, upper, p: dict[str, float], open_upper=()) -> list[str]:
    """The parameters of ``p`` that sit at a limit of their allowed range (within ``BOUND_TOLERANCE`` of the
    range, and no more than of the bound itself). A bound at 0 (no delay, no recovery, a linear course) and the
    upper limit of an ``open_upper`` one ("longer than the recording shows") are the quantity's own, not the fit's."""
    out = []
    for name, lo, hi in zip(names, lower, upper):
        if name not in p:
            continue
        # the range's share, but no more than the bound's own share: a time constant allowed 5-5000 s is at
        # its 5 s bound near 5 s, not up to 55 s
        near_lo, near_hi = (BOUND_TOLERANCE * min(hi - lo, abs(b)) for b in (lo, hi))
        if (lo != 0.0 and p[name] <= lo + near_lo) or (hi != 0.0 and name not in open_upper
                                                      and p[name] >= hi - near_hi):
            out.append(name)
    return out


@dataclass
class KernelInputs:
    """What one effect set changes in the nominal run: the leg, its fitness model, the passive torque,
    a time shift of the whole response, what the sensor adds to the angle, and per-pulse factors on the
    quadriceps' force capacity."""

    leg: LegParams
    fatigue: FatigueParams | None = None
    hamstrings_fatigue: bool = True  # False: the hamstrings' fitness stays at 1
    passive: np.ndarray = field(default_factory=lambda: np.zeros(PASSIVE_LEN))
    delay_s: float = 0.0
    sensor_deg: list = field(default_factory=list)  # functions t_s -> deg added to the model's angle
    # functions (leg, pw_q_pulses_us, delivered_s) -> a factor per pulse on the quadriceps' Fcm and Kcm, from each
    # pulse's PW and the stimulation delivered by then (s of full recruitment, ``models.delivered_activation_s``)
    pulse_gains: list = field(default_factory=list)
    # functions (leg, pw_q_pulses_us, state_before) -> (a joint torque per pulse, N m toward flexion, in force from
    # that quadriceps pulse on; the state after the last pulse): a torque the stimulation drives (a tone), its
    # state carried from one chunk of a long recording to the next (None: the recording's start)
    pulse_torques: list = field(default_factory=list)

    def quadriceps(self, **changes: float) -> None:
        self.leg = replace(self.leg, quadriceps=replace(self.leg.quadriceps, **changes))

    def hamstrings(self, **changes: float) -> None:
        self.leg = replace(self.leg, hamstrings=replace(self.leg.hamstrings, **changes))


@dataclass
class TruthInputs:
    """The generator's kernel inputs for effects in its own forms (which need not be the candidates'):
    the quadriceps as the effects leave it, per-pulse capacity gains, the fitness model, a pulse delay in
    substeps, the passive torque, an Fcm factor that leaves Kcm alone, the sensor's additions, and where the
    protocol stimulates."""

    q: MuscleParams
    h: MuscleParams
    cum_activation_s: np.ndarray  # delivered stimulation after each pulse (s of full recruitment)
    h_s: float
    pw_q_pulses_us: np.ndarray  # each pulse's quadriceps PW
    gains: np.ndarray = None  # type: ignore[assignment]
    torques_nm: np.ndarray = None  # type: ignore[assignment]  # per pulse, a joint torque toward flexion (N m)
    fatigue: FatigueParams | None = None
    delay_steps: int = 0
    passive: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fcm_only: float = 1.0
    viscosity_factor: float = 1.0
    sensor_deg: list = field(default_factory=list)  # functions (t_s, rng) -> deg added to the angle
    glitches: list = field(default_factory=list)  # functions (angle_deg, rng) -> angle_deg, after the sensor's filter
    stimulated: np.ndarray | None = None  # True at each sample with a pulse on either muscle (None: not given)

    def __post_init__(self):
        if self.gains is None:
            self.gains = np.ones(self.cum_activation_s.size)
        if self.torques_nm is None:
            self.torques_nm = np.zeros(self.cum_activation_s.size)


def residual_ratio(fit: Fit, none_fit: Fit, prob, at: np.ndarray) -> float:
    """The squared residual ``fit`` leaves at the samples ``at`` (a mask of ``prob.measured``) over the one
    ``none_fit`` (the model without the effect) leaves there: what an effect does where it must show itself."""
    without = float(np.sum((prob.measured - none_fit.theta_deg)[at] ** 2))
    return float(np.sum((prob.measured - fit.theta_deg)[at] ** 2)) / max(without, 1e-300)


class Effect:
    """One SPEC §6 effect as a fit: parameter names (with units), bounds and a coarse start grid;
    ``choice`` names a 0/1 form switch that is tried both ways only when the hamstrings are stimulated
    (1 is SPEC's form), and then counts as one more parameter. ``shape`` names a continuous parameter
    whose two sides of ``shape_split`` are distinct families of forms, which a local fit moves within but
    seldom across: the best start on each side is polished when the grid leaves it close to the best
    (``shape_start_ratio``). ``needs_hamstrings`` effects are fitted only when the recording stimulates
    them. No effect has a size floor: whether it is named is the evidence's call (``core._select``)."""

    name: ClassVar[str]
    kind: ClassVar[str] = PHYSICS
    names: ClassVar[tuple[str, ...]]
    lower: ClassVar[tuple[float, ...]]
    upper: ClassVar[tuple[float, ...]]
    grid: ClassVar[tuple[tuple[float, ...], ...]]
    choice: ClassVar[str] = ""
    shape: ClassVar[str] = ""
    shape_split: ClassVar[float] = 0.0
    shape_start_ratio: ClassVar[float] = 1.5
    needs_hamstrings: ClassVar[bool] = False
    # time constants whose upper limit stands for "longer than the recording shows" (no recovery seen): that
    # limit is the quantity's own, as a bound at 0 is, not the fit's
    open_upper: ClassVar[tuple[str, ...]] = ()
    fitted: ClassVar[bool] = True  # False: found on the recording itself before the fit (``clean``)
    absorbs_sensor_lag: ClassVar[bool] = False  # True: fits the whole delay itself, no separate sensor lag
    benchmark_part: ClassVar[int | None] = 0  # the benchmark's part that first drew it (earlier parts keep their
    # seeds); None: never drawn on its own
    replaces: ClassVar[str] = ""  # a fitted candidate that what ``clean`` found pins (not tried again when found)
    # the parameters' values at which the effect vanishes (the nominal model): an effect none of whose 95 %
    # intervals excludes its value there is not shown by the recording (``indistinct``)
    null: ClassVar[dict[str, float]] = {}
    protocol_rest_s: ClassVar[tuple[float, float]] = (1.0, 3.0)  # the rests of a random protocol that shows it (s)
    reported_as: ClassVar[str] = ""  # the SPEC §6 name when it differs from ``name`` (one muscle's variant)
    # for the generator and the benchmark
    forms: ClassVar[tuple[str, ...]]
    short: ClassVar[str]
    size_unit: ClassVar[str]

    def at_bound(self, p: dict[str, float]) -> list[str]:
        """The parameters of the fitted ``p`` that sit at a limit of their allowed range the physics does not set
        (``at_bound``): such a fit says the form cannot hold the data, not what the leg does, so it is never named.
        The limits of a form parameter (``shape``, ``choice``) and an ``open_upper`` time constant are the
        quantity's own, not the fit's."""
        exempt = {self.shape, self.choice}
        names = [n for n in self.names if n not in exempt]
        lower = [lo for n, lo in zip(self.names, self.lower) if n not in exempt]
        upper = [hi for n, hi in zip(self.names, self.upper) if n not in exempt]
        return at_bound(names, lower, upper, p, self.open_upper)

    def unidentified(self, intervals: dict[str, tuple[float, float]]) -> list[str]:
        """Every fitted parameter, when each one's 95 % interval is wider than its whole allowed range: the
        recording pins none of them, so the fit says nothing of the leg (one loose parameter, a recovery rate
        on a short recording say, does not: the effect is there, that parameter is not shown); else none."""
        names = [n for n in self.names if n != self.choice and n in intervals]
        wide = [name for name, lo, hi in zip(self.names, self.lower, self.upper)
                if name in names and intervals[name][1] - intervals[name][0] > hi - lo]
        return wide if wide and len(wide) == len(names) else []

    def indistinct(self, intervals: dict[str, tuple[float, float]]) -> list[str]:
        """The ``null`` parameters, when each one's 95 % interval holds its value without the effect: the fit cannot
        tell the effect from its absence (however much it lowers the residual, which real legs' model errors
        share with it); else none."""
        given = [n for n in self.null if n in intervals]
        held = [n for n in given if intervals[n][0] <= self.null[n] <= intervals[n][1]]
        return held if given and len(held) == len(given) else []

    def unsupported(self, fit: Fit, none_fit: Fit, prob) -> dict[str, str]:
        """Why the recording (``prob``: a ``selection.Problem``) does not show what makes this effect itself, per
        parameter, however much ``fit`` gains over ``none_fit`` elsewhere (none by default: the gain is the
        evidence)."""
        return {}

    @property
    def effect(self) -> str:
        """The SPEC §6 effect name this candidate reports."""
        return self.reported_as or self.name

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        """Change the kernel inputs ``k`` by this effect with parameters ``p``."""
        raise NotImplementedError

    def muscle(self, p: dict[str, float], hamstrings_stimulated: bool) -> str | None:
        """The muscle the effect concerns (SPEC §6), None for joint and measurement effects."""
        return "quadriceps"

    def report(self, fit: Fit, leg: LegParams) -> dict[str, float]:
        """The fitted parameters with their derived, physically read sizes (unrounded)."""
        return dict(fit.params[self.name])

    def words(self, fit: Fit, leg: LegParams) -> str:
        """The finding in a sentence or two."""
        raise NotImplementedError

    def clean(self, t_s: np.ndarray, measured_deg: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
              rest_deg: float) -> tuple[np.ndarray, dict[str, float] | None]:
        """An effect found on the recording before the fit (``fitted = False``): the angle with it taken out (NaN at
        the samples to leave out of every fit) and what was found (None when nothing); ``rest_deg``: the leg's rest
        angle in the recording's frame."""
        raise NotImplementedError

    def intervals(self, params: dict[str, float]) -> dict[str, list[float]]:
        """The 95 % intervals of what ``clean`` found, per parameter of ``names`` (none by default)."""
        return {}

    def reported(self, params: dict[str, float]) -> bool:
        """Whether what ``clean`` found is named in the answer."""
        return True

    # the generator's truth
    def draw(self, rng: np.random.Generator, form: str) -> dict:
        """A realistic size of this effect in one of its ``forms``."""
        raise NotImplementedError

    def truth_curve(self, q: MuscleParams, e: dict, leg: LegParams) -> MuscleParams:
        """The quadriceps' recruitment curve as the drawn effect leaves it (before activation is summed)."""
        return q

    def truth(self, t: TruthInputs, e: dict, leg: LegParams) -> None:
        """Change the generator's kernel inputs by the drawn effect ``e``."""
        raise NotImplementedError

    def truth_size(self, e: dict, info: dict) -> float:
        """The size the benchmark compares with ``fitted_size``."""
        raise NotImplementedError

    def fitted_size(self, p: dict[str, float], min_angle_deg: float, leg: LegParams) -> float:
        """The same size, from the reported parameters of a diagnosis."""
        raise NotImplementedError
