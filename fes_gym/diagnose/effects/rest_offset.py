"""sensor_offset read at rest (SPEC §6, measurement): the angle before the first pulse is not the leg's rest.

Before any pulse a paralysed leg hangs at its rest, which the identified leg holds (``theta0``, in the diagnosis'
frame: the identified sensor zero taken off): there the model is exact whatever its error once the muscles pull.
So a still opening rest of at least ``MIN_REST_S`` pins the sensor's zero directly, where a fit over the whole
recording lets a model's own error during stimulation (tens of degrees on real legs) trade with the offset.
Where its level is at least ``MIN_OFFSET_DEG`` and ``SIGMAS`` of its uncertainty off the leg's rest it is named
``sensor_offset`` and taken off the angle before the fit; a smaller one is the leg's own rest that day (or the
sensor's slow noise over a few seconds: taking it off would carry that noise into the rest of the recording)
and is neither named nor taken off. Either way the fitted ``sensor_offset`` is not tried: the rest has said what
the zero is. A recording without such a rest (the generator's) is diagnosed as before, with the fitted
candidate.

What the angle alone cannot tell: a leg whose own rest moved (a tone that holds it extended, a strap that pulls
it) reads the same as a sensor whose zero moved. Before any stimulation of the trial, in a leg with no voluntary
control, the sensor is taken as the one that moved.
"""

from __future__ import annotations

import math

import numpy as np

from fes_gym.diagnose.effects.base import MEASUREMENT, Effect

MIN_REST_S = 2.0  # an opening rest shorter than this is too short to read a level against a slow sensor noise
# the leg's own rest level between trials of one session varies by up to ~0.7 deg (measured on one real session:
# a plausible value, not from the paper): an offset must exceed this to be told from it
MIN_OFFSET_DEG = 1.0
SIGMAS = 3.0
STILL_SPREAD_DEG = 1.0  # an opening rest whose RMS about its median exceeds this still moves: nothing is read off it
NOISE_CORRELATION_S = 1.0  # a slow sensor noise gives one independent reading of the level per second, about
Z95 = 1.959964


def opening_rest(t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray) -> slice:
    """The samples before the first pulse of either muscle (all of them if none)."""
    pulsed = np.flatnonzero((np.asarray(pw_q_us) > 0) | (np.asarray(pw_h_us) > 0))
    return slice(0, int(pulsed[0]) if pulsed.size else len(t_s))


def still_rest(t_s: np.ndarray, angle_deg: np.ndarray) -> tuple[float, float, float] | None:
    """A rest's level (deg, its median), the RMS about it (deg) and its length (s), or None where it is shorter
    than ``MIN_REST_S`` or still moves (that RMS above ``STILL_SPREAD_DEG``): nothing is read off it."""
    rest_s = float(t_s[-1] - t_s[0]) if t_s.size > 1 else 0.0
    if rest_s < MIN_REST_S:
        return None
    level = float(np.median(angle_deg))
    spread = float(np.sqrt(np.mean((angle_deg - level) ** 2)))
    return None if spread > STILL_SPREAD_DEG else (level, spread, rest_s)


class RestOffset(Effect):
    name = "sensor_offset_at_rest"
    reported_as = "sensor_offset"
    kind = MEASUREMENT
    fitted = False
    names = ("offset_deg",)
    lower, upper = (-30.0,), (30.0,)
    grid = ()
    benchmark_part = None  # the generator's sensor_offset draws it (with a rest long enough)
    forms = ()
    short = "offset@rest"
    size_unit = "offset (deg)"
    replaces = "sensor_offset"  # the fitted candidate it pins

    def clean(self, t_s: np.ndarray, measured_deg: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
              rest_deg: float) -> tuple[np.ndarray, dict[str, float] | None]:
        """The angle less the offset its opening rest shows from ``rest_deg`` (the leg's rest) where it is
        ``reported``, and what was found (None where the rest is too short or still moves: nothing is read)."""
        t = np.asarray(t_s, float)
        rest = opening_rest(t, pw_q_us, pw_h_us)
        still = still_rest(t[rest], np.asarray(measured_deg, float)[rest])
        if still is None:
            return measured_deg, None
        level, spread, rest_s = still
        offset = level - rest_deg
        sigma = spread / math.sqrt(max(rest_s / NOISE_CORRELATION_S, 1.0))
        found = {"offset_deg": offset, "offset_sigma_deg": sigma, "rest_s": rest_s}
        return (measured_deg - offset if self.reported(found) else measured_deg), found

    def reported(self, params: dict[str, float]) -> bool:
        """Named only when the offset stands out of the leg's own rest variation and of its uncertainty."""
        return abs(params["offset_deg"]) >= max(MIN_OFFSET_DEG, SIGMAS * params["offset_sigma_deg"])

    def intervals(self, params: dict[str, float]) -> dict[str, list[float]]:
        """The 95 % interval of the offset read at rest."""
        half = Z95 * params["offset_sigma_deg"]
        return {"offset_deg": [params["offset_deg"] - half, params["offset_deg"] + half]}

    def muscle(self, p, hamstrings_stimulated: bool) -> None:
        return None

    def words(self, params: dict[str, float]) -> str:
        return (f" Before the first pulse the leg rests {params['offset_deg']:+.1f} deg off its identified rest "
                f"(over {params['rest_s']:.0f} s): taken as the angle sensor's zero (a measurement effect, not "
                "physics: re-zero the sensor with the leg at rest) and taken off before the fit.")
