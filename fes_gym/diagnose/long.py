"""Long recordings (a lab session of an hour): the diagnosis chooses and fits its model on a bounded first
part, then runs the nominal and the chosen model over the whole recording chunk by chunk.

Choosing a model fits every candidate many times, so its cost grows with the length fitted; one hour
fitted whole takes far more than the 5 minutes and 1 GB a session's diagnosis may (and the candidates'
batch of grids grows with it). A recording longer than ``LONG_RECORDING_S`` is therefore chosen on its
first ``ANALYSED_S`` (fitted on that part's first 70 %, scored on all of it, as a short recording is),
from rest at its start, so a fatigue or drift keeps its meaning; the nominal model and the chosen one
are then integrated over the whole recording in chunks of ``CHUNK_S``, each continuing from the state the
previous one ended in (the grid held is one chunk's). Every figure of SPEC §6's ``fit`` block is then over
the whole recording: held out is everything after the fitted part, an hour's prediction of a model fitted
on minutes. Recordings up to ``LONG_RECORDING_S`` are diagnosed whole, as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from fes_gym.diagnose.models import SCORE_STEP_S, delayed, simulate_effects_streamed
from fes_gym.diagnose.results import Fit
from fes_gym.diagnose.selection import HELDOUT_FRACTION
from fes_gym.model import LegParams
from fes_gym.simulator import simulate

LONG_RECORDING_S = 600.0  # longer recordings: the model chosen on their first ANALYSED_S (plausible value: a
ANALYSED_S = 600.0  # 600 s choice takes about a minute on one core, ~7x the 90 s benchmark cases' data)
CHUNK_S = 60.0  # the whole recording integrated in chunks of this length


@dataclass
class Whole:
    """The recording and the models over its whole length.

    Fields: ``measured_deg`` (outliers cleaned), ``nominal_deg`` (the nominal model as simulated),
    ``base_deg`` (the nominal model seen through the sensor: its fitted lag), ``corrected_deg`` (the chosen
    model, its lag included), all at the samples ``t_s``; ``windowing``: how a long recording was analysed
    (None for one diagnosed whole)."""

    t_s: np.ndarray
    measured_deg: np.ndarray
    nominal_deg: np.ndarray
    base_deg: np.ndarray
    corrected_deg: np.ndarray
    windowing: dict | None = None

    def heldout_fraction(self, n_fit: int) -> float:
        """The share of the recording held out of every fit: that of a short one, or all after the fitted part."""
        if self.windowing is None:
            return HELDOUT_FRACTION
        t = self.t_s
        return round(1.0 - float(t[n_fit] - t[0]) / float(t[-1] - t[0]), 4)


def analysed_samples(t_s: np.ndarray, progress: Callable[[str], None] | None = None) -> int:
    """How many samples, from the first, the model is chosen on: all of a recording up to ``LONG_RECORDING_S``,
    else those of its first ``ANALYSED_S`` (and ``progress`` is told so)."""
    if t_s[-1] - t_s[0] <= LONG_RECORDING_S:
        return int(t_s.size)
    n = int(np.searchsorted(t_s, t_s[0] + ANALYSED_S, side="right"))
    if progress:
        progress(f"{t_s[-1] - t_s[0]:.0f} s recording: the model is chosen on its first {t_s[n - 1] - t_s[0]:.0f} s")
    return n


def _chunk_samples(t_s: np.ndarray) -> int:
    return max(2, int(round(CHUNK_S * (t_s.size - 1) / (t_s[-1] - t_s[0]))))


def nominal_streamed(leg: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
                     recorded_pw: bool) -> np.ndarray:
    """The nominal model's knee angle (deg) over the whole recording, simulated chunk by chunk, each from the
    state the previous one ended in (``fes_gym.simulator.simulate``'s ``state``)."""
    out = np.empty(t_s.size)
    step, state = _chunk_samples(t_s), None
    for a in range(0, t_s.size - 1, step):
        b = min(a + step, t_s.size - 1) + 1
        res = simulate(leg, t_s[a:b], pw_q_us[a:b], pw_h_us[a:b], state=state, recorded_pw=recorded_pw)
        out[a:b], state = res.theta_deg, res.final_state
    return out


def _seen(t_s: np.ndarray, theta_deg: np.ndarray, fit: Fit) -> np.ndarray:
    """A model's angle as the sensor shows it: delayed by the measurement lag fitted with it."""
    return delayed(t_s, theta_deg, fit.lag_s) if fit.lag_s > 0 else theta_deg


def extend(leg: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray, measured_deg: np.ndarray,
           base: Fit, final: Fit, n_fit: int, n_analysed: int, recorded_pw: bool,
           progress: Callable[[str], None] | None = None) -> Whole:
    """The nominal model (``base``: seen through the sensor) and the chosen one (``final``) over the whole
    recording, in chunks; ``windowing`` says which parts were fitted, scored and held out."""
    say = progress or (lambda line: None)
    nominal = nominal_streamed(leg, t_s, pw_q_us, pw_h_us, recorded_pw)
    say(f"nominal model over the whole {t_s[-1] - t_s[0]:.0f} s")
    theta, _ = simulate_effects_streamed(leg, t_s, pw_q_us, pw_h_us, [base.params, final.params],
                                         _chunk_samples(t_s), SCORE_STEP_S)
    say(f"chosen model ({'+'.join(final.effects) or 'none'}) over the whole recording")
    t0 = float(t_s[0])
    windowing = {
        "duration_s": round(float(t_s[-1]) - t0, 3),
        "analysed_s": [round(t0, 3), round(float(t_s[n_analysed - 1]), 3)],
        "fitted_s": [round(t0, 3), round(float(t_s[n_fit - 1]), 3)],
        "heldout_s": [round(float(t_s[n_fit]), 3), round(float(t_s[-1]), 3)],
        "chunk_s": CHUNK_S,
        "how": (f"recording longer than {LONG_RECORDING_S:g} s: candidates fitted and scored on the analysed part "
                f"only (candidates' NRMSD there); nominal and chosen model then run over the whole recording in "
                f"{CHUNK_S:g} s chunks, state carried; fit figures over the whole recording"),
    }
    return Whole(t_s, measured_deg, nominal, _seen(t_s, theta[0], base), _seen(t_s, theta[1], final), windowing)


def windowing_words(w: dict | None) -> str:
    """How a long recording was analysed, in one sentence ('' for one diagnosed whole)."""
    if w is None:
        return ""
    return (f" The recording lasts {w['duration_s']:.0f} s: the model was chosen on its first "
            f"{w['analysed_s'][1] - w['analysed_s'][0]:.0f} s (fitted on the first "
            f"{w['fitted_s'][1] - w['fitted_s'][0]:.0f} s), then run over the whole recording: the held-out "
            f"figures are its prediction of the {w['heldout_s'][1] - w['heldout_s'][0]:.0f} s after the fitted part.")
