"""tonic_extension: an extensor tone that the quadriceps' stimulation builds and that persists between bursts.

The form: a tone z (0..1) follows the quadriceps' recruitment a_k of each pulse (0 between bursts) through one
first-order lag of time constant tau, and pulls the knee toward extension with tone_nm x z:

    z_k = z_(k-1) exp(-T / tau) + a_k (1 - exp(-T / tau))        (T: the pulse period)

Why this form: after stimulation a paralysed leg is expected to fall back to its rest within a few swings (the
paper's passive joint). Real sessions show the leg staying extended by degrees after the last burst and drifting
toward extension within a long trial: a tone that the stimulation raises and that outlasts it by seconds to
minutes (stimulation-evoked extensor spasticity, or a residual tetanic tension, in an SCI leg). It is a torque
on the joint that no PW command holds, so a capacity or a recruitment change (which act only while pulses
arrive) cannot hold it, and a sensor's drift (which does not pull the leg: it swings about the same rest) does
not look like it. The time constant's upper limit stands for "longer than the recording shows".

So it is named only where the recording shows it outlast the stimulation (``unsupported``): in the rests after
stimulation (no pulse for ``RELAXED_S``, when the muscle's own force has relaxed), at least ``MIN_REST_S`` of them,
the tone must remove at least ``MIN_REST_SHARE`` of what the model without it leaves there. Where the stimulation
never stops, or the leg is back at rest as soon as it does, a slow extension during stimulation is a force the
model's muscle lacks (its slow dynamics, a weak antagonist), not a tone, and the angle cannot say which.

What the angle alone cannot tell: a tone from the stimulated quadriceps and one from a reflex of another
extensor look alike; both are named as this tone of the quadriceps' stimulation.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numba import njit
from scipy import signal

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs, residual_ratio
from fes_gym.model import LegParams
from fes_gym.model.equations import recruitment
from fes_gym.model.layout import QUAD

RELAXED_S = 0.5  # after the last pulse of either muscle: its force has relaxed (tau_c + tau_r: tens of ms)
MIN_REST_S = 1.0  # of such rests, the least that can show a tone outlasting the stimulation
MIN_REST_SHARE = 0.25  # of the no-tone model's squared residual there, what the tone must remove


@njit(cache=True)
def _recruited(pw_us, p):
    """Each pulse's quadriceps recruitment (Eq. 3) on the curve of parameters p."""
    out = np.empty(pw_us.size)
    for j in range(pw_us.size):
        out[j] = recruitment(pw_us[j], p, QUAD)
    return out


def tone(leg: LegParams, pw_q_pulses_us: np.ndarray, time_constant_s: float, before: float | None = None
         ) -> np.ndarray:
    """The tone z after each pulse (0..1), from ``before`` (None: 0, a rested leg) on, driven by each pulse's
    recruitment on ``leg``'s curve."""
    drive = _recruited(np.asarray(pw_q_pulses_us, float), leg.to_array())
    if drive.size == 0:
        return drive
    keep = math.exp(-1.0 / (leg.frequency_hz * time_constant_s))
    zi = [keep * (before or 0.0)]
    return signal.lfilter([1.0 - keep], [1.0, -keep], drive, zi=zi)[0]


def tonic_torques(leg: LegParams, pw_q_pulses_us: np.ndarray, p: dict[str, float], before: float | None = None
                  ) -> tuple[np.ndarray, float | None]:
    """Per pulse, the tone's joint torque (N m toward flexion: negative, it extends), and the tone after the last."""
    z = tone(leg, pw_q_pulses_us, p["time_constant_s"], before)
    return -p["tone_nm"] * z, (float(z[-1]) if z.size else before)


def after_stimulation(t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray) -> np.ndarray:
    """True at each sample at least ``RELAXED_S`` after the last pulse of either muscle, once one was delivered."""
    t = np.asarray(t_s, float)
    pulsed = (np.asarray(pw_q_us) > 0) | (np.asarray(pw_h_us) > 0)
    last = np.maximum.accumulate(np.where(pulsed, t, -np.inf))
    return np.isfinite(last) & (t - last >= RELAXED_S)


class TonicExtension(Effect):
    name = "tonic_extension"
    null = {"tone_nm": 0.0}
    names = ("tone_nm", "time_constant_s")
    # at full recruitment the tone may reach what the stimulated quadriceps itself pulls (tens of N m on these
    # legs: plausible values, not from the paper); the time constant from ten times the muscle's own relaxation to
    # beyond any trial
    lower, upper = (0.0, 1.0), (40.0, 600.0)
    grid = ((0.5, 2.0, 6.0), (5.0, 30.0, 120.0))
    open_upper = ("time_constant_s",)
    benchmark_part = 6  # after every part drawn before it (low_threshold_fatigue: 5): their seeds stay as they were
    forms = ("lowpass",)
    short = "tonic"
    size_unit = "tone at full recruitment (N m)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.pulse_torques.append(lambda leg, pw_us, before: tonic_torques(leg, pw_us, p, before))

    def unsupported(self, fit, none_fit, prob) -> dict[str, str]:
        rests = after_stimulation(prob.t, prob.pw_q_us, prob.pw_h_us) & (prob.counted > 0)
        rest_s = float(rests.sum() * (prob.t[-1] - prob.t[0]) / max(prob.n - 1, 1))
        if rest_s < MIN_REST_S:
            return {"tone_nm": f"the recording holds {rest_s:.1f} s of rest after stimulation (at least "
                               f"{MIN_REST_S:g} s are needed to show a tone that outlasts it)"}
        removed = 1.0 - residual_ratio(fit, none_fit, prob, rests)
        if removed < MIN_REST_SHARE:
            return {"tone_nm": f"removes {100 * removed:.0f} % of the residual in the {rest_s:.1f} s of rest after "
                               f"stimulation (at least {100 * MIN_REST_SHARE:.0f} %: a tone outlasts the pulses)"}
        return {}

    def words(self, fit, leg) -> str:
        p = fit.params[self.name]
        return (f"A tonic extension persists between bursts: a tone that the quadriceps' stimulation builds and that "
                f"relaxes with a time constant of {p['time_constant_s']:.0f} s pulls the knee toward extension, up to "
                f"{p['tone_nm']:.1f} N m after a long burst at full recruitment (no PW command holds it: it is "
                "the leg's, not the stimulator's).")

    def draw(self, rng, form: str) -> dict:
        return {"effect": self.name, "form": form, "tone_nm": rng.uniform(1.0, 4.0),
                "time_constant_s": rng.uniform(10.0, 60.0)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        t.torques_nm = t.torques_nm + tonic_torques(replace(leg, quadriceps=t.q), t.pw_q_pulses_us, e)[0]

    def truth_size(self, e: dict, info: dict) -> float:
        return e["tone_nm"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["tone_nm"]
