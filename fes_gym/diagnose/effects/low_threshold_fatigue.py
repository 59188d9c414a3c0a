"""low_threshold_fatigue: the quadriceps' units recruited first (low threshold, near the electrode) lose force
with the stimulation delivered, while those recruited only at high PW hold.

The form: the recruitment curve's threshold (Eq. 3's c3, its half point) rises with the stimulation delivered
D (s of full recruitment, fatigue's cumulative activation), r us per s of D at first, slowing toward a
ceiling r / s:

    c3(D) = c3 + r (1 - exp(-s D)) / s        (s = 0: a linear rise, no ceiling)

Why a threshold that rises, and not a capacity that falls:

- it is what the recordings show: the half point moving right costs a pulse on the curve's low end (a 200 us
  floor on a 210 us half point) most of its force, while one on its saturated top (400 us) recruits nearly as
  much. ``fatigue`` scales every PW alike; ``recruitment_shift`` is a move there from the first pulse.
- it is what the axons do: the units nearest the electrode fire at every pulse, down to the lowest PW, and
  sustained firing raises an axon's threshold (activity-dependent hyperpolarisation, by tens of % within
  minutes), a rise that saturates. A high PW still fires the units whose threshold rose, so the curve's top
  holds. (Units that simply tired would lose their share at every PW, the top's too: the real session's
  400 us plateaus, holding while its 200 us floor faded, do not show that.)

In the kernel the moved curve is a factor per pulse on the quadriceps' Fcm and Kcm, alpha(PW_k at c3(D_k)) /
alpha(PW_k at c3): the contractile drive is alpha Fcm, so that is the moved curve's force exactly. SPEC's fitness
equation, when a fatigue is fitted with it, still sees the unmoved alpha. D follows the nominal curve (as other
effects leave it), not the moved one: the units that no longer fire are still stimulated.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numba import njit
from scipy import signal

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs
from fes_gym.model import LegParams
from fes_gym.model.equations import recruitment
from fes_gym.model.layout import C3, QUAD

MIN_SATURATION_PER_S = 1e-12  # s = 0 runs as 1e-12: linear to 1e-12 over any recording


@njit(cache=True)
def _recruited_ratio(pw_us, p, rise):
    """Per pulse, what the quadriceps' curve recruits with its threshold risen by ``rise`` (fractions of the PW
    scale) over what it recruits unmoved; 1 where no pulse is delivered."""
    out = np.ones(pw_us.size)
    moved = p.copy()
    for j in range(pw_us.size):
        alpha = recruitment(pw_us[j], p, QUAD)
        if alpha > 0.0:
            moved[QUAD + C3] = p[QUAD + C3] + rise[j]
            out[j] = recruitment(pw_us[j], moved, QUAD) / alpha
    return out


def threshold_gains(leg: LegParams, pw_q_pulses_us: np.ndarray, rise_us: np.ndarray) -> np.ndarray:
    """Per pulse, the quadriceps' force factor of a threshold risen by ``rise_us`` (per pulse) on ``leg``'s curve."""
    pw = np.asarray(pw_q_pulses_us, float)
    return _recruited_ratio(pw, leg.to_array(), np.asarray(rise_us, float) / leg.pw_scale_us)


def threshold_rise_us(p: dict[str, float], delivered_s):
    """The threshold's rise (us) once ``delivered_s`` (s of full recruitment) is delivered."""
    s = max(p["saturation_per_s"], MIN_SATURATION_PER_S)
    return p["rise_rate_us_per_s"] * -np.expm1(-s * np.asarray(delivered_s, float)) / s


def _truth_rise_us(e: dict, cum_activation_s: np.ndarray, pulse_period_s: float) -> np.ndarray:
    """The drawn effect's threshold rise after each pulse (us): toward a ceiling with the stimulation delivered,
    which in the ``recovering`` form decays between pulses (time constant ``t_rec_s``: the units recover in rests)."""
    delivered = cum_activation_s
    if e["form"] == "recovering":
        steps = np.diff(cum_activation_s, prepend=0.0)
        delivered = signal.lfilter([1.0], [1.0, -math.exp(-pulse_period_s / e["t_rec_s"])], steps)
    return e["ceiling_us"] * -np.expm1(-delivered / e["delivered_scale_s"])


class LowThresholdFatigue(Effect):
    name = "low_threshold_fatigue"
    null = {"rise_rate_us_per_s": 0.0}
    names = ("rise_rate_us_per_s", "saturation_per_s")
    # a random 90 s protocol delivers ~17 s of full recruitment: a rise of up to ~300 us over 1 s of it, and a
    # ceiling approached within 0.5 s (s = 2) is a recruitment shift, not this
    lower, upper = (0.0, 0.0), (300.0, 2.0)
    grid = ((3.0, 10.0, 30.0, 90.0), (0.02, 0.2))
    benchmark_part = 5  # after every part drawn before it (unstimulated_movement: 4): their seeds stay as they were
    forms = ("ceiling", "recovering")
    short = "low-thr fat"
    size_unit = "threshold rise by the end (us)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.pulse_gains.append(lambda leg, pw_us, delivered_s: threshold_gains(leg, pw_us,
                                                                             threshold_rise_us(p, delivered_s)))

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["threshold_rise_end_us"] = float(threshold_rise_us(p, fit.delivered_s))
        p["half_point_end_us"] = leg.quadriceps.c3 * leg.pw_scale_us + p["threshold_rise_end_us"]
        if p["saturation_per_s"] * fit.delivered_s >= 1.0:  # the recording reaches 63 % of the ceiling
            p["ceiling_us"] = p["rise_rate_us_per_s"] / p["saturation_per_s"]
        return p

    def words(self, fit, leg) -> str:
        p = self.report(fit, leg)
        half_us = leg.quadriceps.c3 * leg.pw_scale_us
        rise = p["threshold_rise_end_us"]
        kept = 100.0 * threshold_gains(leg, np.array([half_us, leg.pw_max_us]), np.full(2, rise))
        course = (f"slowing toward a ceiling of {p['ceiling_us']:.0f} us" if "ceiling_us" in p
                  else "no ceiling reached")
        return (f"The quadriceps' low-threshold units fatigue: its recruitment threshold rises with the stimulation "
                f"delivered, by {rise:.0f} us by the end (half recruitment at {p['half_point_end_us']:.0f} us instead "
                f"of {half_us:.0f} us), so a {half_us:.0f} us pulse then recruits {kept[0]:.0f} % of its first force "
                f"while a {leg.pw_max_us:.0f} us one keeps {kept[1]:.0f} %. The rise starts at "
                f"{p['rise_rate_us_per_s']:.1f} us per s of full stimulation (all fibres recruited), {course}.")

    def draw(self, rng, form: str) -> dict:
        u = rng.uniform
        if form == "ceiling":
            return {"effect": self.name, "form": form, "ceiling_us": u(40.0, 90.0), "delivered_scale_s": u(4.0, 15.0)}
        # a higher ceiling: the rests give part of the rise back
        return {"effect": self.name, "form": form, "ceiling_us": u(50.0, 100.0), "delivered_scale_s": u(4.0, 15.0),
                "t_rec_s": u(30.0, 90.0)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        rise = _truth_rise_us(e, t.cum_activation_s, 1.0 / leg.frequency_hz)
        t.gains *= threshold_gains(replace(leg, quadriceps=t.q), t.pw_q_pulses_us, rise)

    def truth_size(self, e: dict, info: dict) -> float:
        rise = _truth_rise_us(e, info["cum_activation_s"], info["pulse_period_s"])
        return float(rise[-1]) if rise.size else 0.0

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["threshold_rise_end_us"]
