"""The ranges a quantity given by a user (an argument, a file's line, a keyword of ``gym.make``) must lie in, and
the one check of them, so that the commands and the Python API refuse the same values in the same words:
``WHAT = VALUE: must be in [LO, HI] UNIT``. The ranges of a leg's own values (``FCM_RANGE_N``,
``FREQUENCY_RANGE_HZ``, ``MASS_RANGE_KG``) are ``fes_gym.model.params``'."""

from __future__ import annotations

import math
from numbers import Real

from fes_gym.errors import InputError

FCM_NOTE = "a human quadriceps"  # why FCM_RANGE_N ends where it does
# Eq. 11 weights (plausible bounds): 0 leaves a term out; above 1e6 no weighting means anything more, and far above
# it a step's cost overflows to -inf
WEIGHT_RANGE = (0.0, 1e6)
# SPEC 2 fitness model (plausible bounds): a floor from none to full capacity; time constants from a muscle that
# tires within a second to one that barely tires in a day (SPEC's defaults: 30 s and 50 s)
FATIGUE_RANGES = {"mu_min": ((0.0, 1.0), ""), "t_fat_s": ((1.0, 1e5), "s"), "t_rec_s": ((1.0, 1e5), "s")}
OBS_NOISE_RANGE_DEG = (0.0, 90.0)  # a sensor noise beyond the knee's whole range measures nothing
KNEE_ANGLE_RANGE_DEG = (-60.0, 240.0)  # beyond any knee: hyperextension to a folded leg (plausible bounds)
# a sample time in s: a log's clock may be Unix time (1.7e9 s); far beyond it a number is not a time in s (and
# the differences of two such times overflow)
TIME_RANGE_S = (-1e12, 1e12)
CURRENT_RANGE_MA = (0.0, 150.0)  # a stimulation current: surface stimulators deliver up to 100-150 mA (plausible)
CURRENT_NOTE = "a surface stimulator's range"  # why CURRENT_RANGE_MA ends where it does


def allowed(bounds: tuple[float, float], unit: str = "", note: str = "") -> str:
    """'in [LO, HI] UNIT (NOTE)': the words every refusal of a range uses."""
    lo, hi = bounds
    return f"in [{lo:g}, {hi:g}]" + (f" {unit}" if unit else "") + (f" ({note})" if note else "")


def check_range(what: str, value, bounds: tuple[float, float], unit: str = "", note: str = "") -> float:
    """``value`` as a float when it is a finite real number (not a bool) within ``bounds``; else an InputError
    (a ValueError) ``WHAT = VALUE: must be in [LO, HI] UNIT (NOTE)``."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InputError(f"{what} = {value!r}: must be a number {allowed(bounds, unit, note)}")
    lo, hi = bounds
    if not (math.isfinite(value) and lo <= value <= hi):  # NaN fails too
        raise InputError(f"{what} = {_shown(float(value))}: must be {allowed(bounds, unit, note)}")
    return float(value)


def _shown(value: float) -> str:
    """The number as short as it reads back exactly (5, 1e+308; 100.0001 rather than a rounded 100)."""
    short = f"{value:g}"
    return short if not math.isfinite(value) or float(short) == value else repr(value)
