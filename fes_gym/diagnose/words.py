"""The diagnosis in sentences a clinician's engineer can act on."""

from __future__ import annotations

import math

import numpy as np

from fes_gym.diagnose.effects import CANDIDATES, PHYSICS
from fes_gym.diagnose.results import Fit
from fes_gym.diagnose.signals import NoiseFloor, lowpass, windows
from fes_gym.diagnose.signature import NO_PATTERN, describe_signature
from fes_gym.model import LegParams


def remaining_words(t_s, measured_deg, model_deg, noise: NoiseFloor, leg: LegParams, pw_h_us=None) -> str:
    """Size and place of what a model leaves above the noise, in words."""
    r = np.asarray(measured_deg) - np.asarray(model_deg)
    ratio = float(np.sqrt(np.mean(r**2))) / max(noise.rms_deg, 1e-12)
    lifted = (math.degrees(leg.theta0_rad) - np.asarray(model_deg)) > 5.0
    share = 100.0 * float((r[lifted] ** 2).sum() / max((r**2).sum(), 1e-12))
    ham = ""
    if pw_h_us is not None and np.any(np.asarray(pw_h_us) > 0):
        on = np.asarray(pw_h_us) > 0
        k = max(1, int(round(0.5 * noise.fs_hz)))  # and the half second after each hamstring burst
        on = np.convolve(on.astype(float), np.ones(k + 1))[: on.size] > 0
        ham = f", {100.0 * float((r[on] ** 2).sum() / max((r**2).sum(), 1e-12)):.0f} % while the hamstrings pull"
    smooth = np.abs(lowpass(r, noise.fs_hz))
    ws = windows(t_s, r, noise)
    where = ""
    if ws:
        peak = max(ws, key=lambda w: smooth[(t_s >= w[0]) & (t_s <= w[1])].max())
        where = f", largest at {peak[0]:.1f}-{peak[1]:.1f} s ({len(ws)} window(s) in all)"
    return (f"What remains is {ratio:.1f}x the noise floor (RMS), {share:.0f} % of it while stimulation lifts the "
            f"leg{ham}{where}")


def explain(ranked: list[str], final: Fit, leg: LegParams, sig_text: str, unexplained: bool, res_sig: dict | None,
            remaining: str = "") -> str:
    """One or two sentences a clinician's engineer can act on."""
    if not ranked:
        if unexplained:
            return ("The recording departs from the model beyond the noise, but none of the known effects "
                    "explains it. " + (sig_text if sig_text != NO_PATTERN else remaining + ": no simple pattern."))
        return "The recording matches the nominal model within measurement noise: no effect is needed."
    parts = [CANDIDATES[e].words(final, leg) for e in ranked]
    text = parts[0] if len(parts) == 1 else parts[0] + " In addition, " + parts[1][0].lower() + parts[1][1:]
    if all(CANDIDATES[e].kind != PHYSICS for e in ranked):
        text = "The leg behaves as its model: what differs is the sensor's. " + text
    if unexplained:
        rest = describe_signature(res_sig) if res_sig else NO_PATTERN
        text += " Structure above the noise remains after this correction. " + remaining + (
            "; " + rest.removeprefix("Signature: ") if rest != NO_PATTERN else
            ": no simple pattern in strength, angle, PW or timing, so the effect's form likely differs from the "
            "candidate's (or a further effect is at work).")
    return text
