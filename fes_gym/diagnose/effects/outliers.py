"""outliers (SPEC §6, a measurement effect): isolated samples far from their neighbours (spikes, dropouts).

Not fitted: found on the recording itself before anything else (a sample far from the median of its
neighbourhood, beyond what the recording's own sample-to-sample noise allows), replaced by the
interpolation of its neighbours, and reported with their number and size."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from fes_gym.diagnose.effects.base import MEASUREMENT, Effect, TruthInputs

OUTLIER_SIGMA = 10.0  # a sample this many robust sigmas from its neighbourhood's median is an outlier ...
OUTLIER_MIN_DEG = 1.5  # ... and at least this far (a smooth knee angle at 100 Hz never jumps so)
NEIGHBOURHOOD = 5  # samples in the median


def _glitches(x: np.ndarray, d: np.ndarray, limit: float) -> np.ndarray:
    """Runs of one or two samples far from their neighbourhood's median that stand off both samples around
    the run the same way (a fast movement's kink stands off one side only)."""
    far = np.concatenate(([False], np.abs(d) > limit, [False]))
    edges = np.flatnonzero(np.diff(far.astype(int)))
    bad = np.zeros(x.size, bool)
    for i0, i1 in zip(edges[::2], edges[1::2]):  # the run is x[i0:i1]
        if i1 - i0 > 2 or i0 == 0 or i1 == x.size:
            continue
        run = x[i0:i1]
        before, after = run - x[i0 - 1], run - x[i1]
        if np.all(np.sign(before) == np.sign(before[0])) and np.all(np.sign(after) == np.sign(before[0])) \
                and min(np.abs(before).min(), np.abs(after).min()) > limit:
            bad[i0:i1] = True
    return bad


class Outliers(Effect):
    name = "outliers"
    kind = MEASUREMENT
    fitted = False
    names = ()
    lower = upper = grid = ()
    benchmark_part = 1
    forms = ("spikes", "dropouts")
    short = "outliers"
    size_unit = "samples"

    def clean(self, t_s: np.ndarray, measured_deg: np.ndarray, pw_q_us: np.ndarray | None = None,
              pw_h_us: np.ndarray | None = None,
              rest_deg: float | None = None) -> tuple[np.ndarray, dict[str, float] | None]:
        """The recording with its outliers replaced by their neighbours' interpolation, and what was found
        (None when nothing). The PW plays no part: a sample is an outlier whatever the stimulation."""
        d = measured_deg - ndimage.median_filter(measured_deg, NEIGHBOURHOOD, mode="nearest")
        step = np.diff(measured_deg)
        # the noise's scale from the median residual and from sample-to-sample steps (a filtered noise is
        # smooth at one sample and shows in the steps only)
        sigma = 1.4826 * max(float(np.median(np.abs(d - np.median(d)))),
                             float(np.median(np.abs(step - np.median(step)))) / np.sqrt(2.0))
        bad = _glitches(measured_deg, d, max(OUTLIER_SIGMA * sigma, OUTLIER_MIN_DEG))
        if not bad.any() or bad.mean() > 0.1:  # more than one sample in ten is not isolated: leave it
            return measured_deg, None
        out = measured_deg.copy()
        out[bad] = np.interp(t_s[bad], t_s[~bad], measured_deg[~bad])
        return out, {"count": float(bad.sum()), "share_pct": 100.0 * float(bad.mean()),
                     "largest_deg": float(np.abs(d[bad]).max()), "first_at_s": float(t_s[bad][0])}

    def muscle(self, p, hamstrings_stimulated: bool) -> None:
        return None

    def words(self, params: dict[str, float]) -> str:
        return (f" {params['count']:.0f} isolated sample(s) stand far from their neighbours (up to "
                f"{params['largest_deg']:.1f} deg, the first at {params['first_at_s']:.2f} s): taken as the sensor's "
                "outliers, a measurement effect, and replaced by their neighbours before the diagnosis.")

    def draw(self, rng, form: str) -> dict:
        return {"effect": self.name, "form": form, "share_pct": rng.uniform(0.2, 1.0),
                "size_deg": rng.uniform(8.0, 15.0)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        def glitch(angle_deg, rng):
            out = angle_deg.copy()
            at = rng.choice(out.size, max(1, round(e["share_pct"] / 100.0 * out.size)), replace=False)
            e["count"] = int(at.size)
            if e["form"] == "dropouts":
                out[at] = 0.0  # the sensor reads 0 for one sample
            else:
                out[at] += e["size_deg"] * rng.choice((-1.0, 1.0), at.size) * rng.uniform(0.5, 1.0, at.size)
            return out

        t.glitches.append(glitch)

    def truth_size(self, e: dict, info: dict) -> float:
        return e.get("count", 0)

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["count"]
