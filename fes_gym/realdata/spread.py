"""What a session's trials already differ by, and so the smallest change one trial can be shown to add.

A trial's diagnosis names an effect against the model in force; on a real leg that model is off by what the
session's trials differ among themselves, before anything else happens. So an effect in one trial (a sensor whose
zero is off or drifts, an angle that lags, a force that changes) stands out only where it is larger than the spread
the session's own trials show in the same quantity. Measured here on the walked trials:

- the still opening rest's level (deg; before the first pulse, at least ``rest_offset.MIN_REST_S`` long and no more
  than ``rest_offset.STILL_SPREAD_DEG`` about its median): what a ``sensor_offset`` must exceed;
- its slope (deg/min, a straight line fitted over that rest): what a ``sensor_drift`` must exceed. A leg that is
  still settling after the previous trial reads as a sloping rest, so this is the leg's creep and the sensor's
  drift together, which the angle alone cannot part;
- the quadriceps delay (ms) and capacity (ln of the factor on the identified force scale) that each trial refits
  in-sample (``session.refit_state``): what an ``electromechanical_delay`` and a ``force_capacity_shift`` must
  exceed.

The smallest change told apart is ``SPREAD_FACTOR`` x the trials' standard deviation (in ln for the capacity,
reported as a factor), a plausible rule, not from the paper: a change inside it is one the session's trials already
differ by. Quantities with fewer than ``MIN_TRIALS`` trials are reported without a spread.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from fes_gym.diagnose.effects.rest_offset import opening_rest, still_rest

SPREAD_FACTOR = 2.0
MIN_TRIALS = 3
# quantity -> (the effect it bounds, its unit, whether its spread is taken in ln and reported as a factor)
QUANTITIES = {
    "opening_rest_level_deg": ("sensor_offset", "deg", False),
    "opening_rest_slope_deg_per_min": ("sensor_drift", "deg/min", False),
    "quadriceps_delay_ms": ("electromechanical_delay", "ms", False),
    "quadriceps_capacity_factor": ("force_capacity_shift", "factor", True),
}


def opening_rest_line(rec) -> tuple[float, float] | None:
    """The still opening rest's level (deg, its median) and slope (deg/min), or None where the recording has no
    such rest (too short, or moving: ``rest_offset``'s rule)."""
    rest = opening_rest(rec.t_s, rec.pw_q_us, rec.pw_h_us)
    ok = rec.angle_measured()[rest] & np.isfinite(rec.knee_angle_deg[rest])  # a NaN sample is no measurement
    t, y = rec.t_s[rest][ok], rec.knee_angle_deg[rest][ok]
    still = still_rest(t, y) if t.size >= 3 else None  # a line needs three samples
    if still is None:
        return None
    slope_deg_per_s = float(np.polyfit(t - t[0], y, 1)[0])
    return still[0], 60.0 * slope_deg_per_s


def _per_trial(trials, recordings) -> dict[str, dict[str, float]]:
    """Each quantity's value on each walked trial that shows it."""
    values: dict[str, dict[str, float]] = {name: {} for name in QUANTITIES}
    for tr, rec in zip(trials, recordings):
        line = opening_rest_line(rec)
        if line is not None:
            values["opening_rest_level_deg"][tr.trial], values["opening_rest_slope_deg_per_min"][tr.trial] = line
        delay_s = tr.delays_s.get("forecast", {}).get("in_sample")
        if tr.teaches_capacity and delay_s is not None:
            values["quadriceps_delay_ms"][tr.trial] = 1e3 * delay_s
            values["quadriceps_capacity_factor"][tr.trial] = tr.in_sample_capacity
    # a value that is no finite number (a factor no positive one) shows nothing: it would make the SD NaN
    return {name: {k: x for k, x in v.items() if _finite(x) and (x > 0 or not QUANTITIES[name][2])}
            for name, v in values.items()}


def _finite(x) -> bool:
    return isinstance(x, numbers.Real) and math.isfinite(x)


def trial_spread(trials, recordings) -> dict:
    """JSON-ready: per quantity (``QUANTITIES``) its value per trial, the trials' standard deviation and the smallest
    change told apart from it (module docstring); None where fewer than ``MIN_TRIALS`` trials show it."""
    out = {}
    for name, per_trial in _per_trial(trials, recordings).items():
        effect, unit, in_ln = QUANTITIES[name]
        v = np.array(list(per_trial.values()), float)
        v = np.log(v) if in_ln else v
        sd = float(np.std(v, ddof=1)) if v.size >= MIN_TRIALS else None
        smallest = None if sd is None else SPREAD_FACTOR * sd
        out[name] = {"effect": effect, "unit": unit, "trials": len(per_trial),
                     "per_trial": {k: round(x, 4) for k, x in per_trial.items()},
                     "sd": None if sd is None else round(sd, 4),
                     "smallest_told_apart": None if smallest is None else round(
                         math.exp(smallest) if in_ln else smallest, 4)}
    return {"rule": f"{SPREAD_FACTOR:g} x the walked trials' standard deviation (in ln for a factor), at least "
                    f"{MIN_TRIALS} trials", "quantities": out}


def spread_md(spread: dict) -> list[str]:
    """The spread in words: a README section."""
    lines = ["## What one trial can be shown to add", "",
             "Against the model in force a trial is off by what the session's trials already differ by "
             "(`fes_gym/realdata/spread.py`). An effect added to one trial stands out only beyond that spread "
             f"(the smallest change told apart: {spread['rule']}; a plausible rule). The opening rest's slope holds "
             "the leg's own settling and the sensor's drift together: the angle alone cannot part them.", "",
             "| quantity | the effect it bounds | trials | SD | smallest change told apart |", "|---|---|---|---|---|"]
    for name, q in spread["quantities"].items():
        factor, small = q["unit"] == "factor", q["smallest_told_apart"]
        sd = "-" if q["sd"] is None else f"{q['sd']:.3g}" + (" (ln)" if factor else "")
        small = "-" if small is None else (f"x{small:.2f}" if factor else f"{small:.3g} {q['unit']}")
        lines.append(f"| {name} | {q['effect']} | {q['trials']} | {sd} | {small} |")
    return lines + [""]
