"""The sensor's noise floor measured on the recording's own rests, colour included.

A rest is a stretch with no pulse on either muscle, at least ``SETTLE_S`` after the last one, where the leg is
still: it is cut into pieces of about ``PIECE_S``, each less its straight-line trend (the leg's slow settling).
Where the leg swung, the rest starts once the fitted free swing's envelope has fallen below a quarter of the
floor, and any piece that still moves is left out by its RMS against the still ones. The noise's
autocovariance up to ``MAX_LAG_S`` is solved from the pieces' lagged products with the bias that removing each
piece's line leaves in them corrected exactly (a linear system, no model of the noise's shape), so a slow
(coloured) noise is measured at its full RMS, not at the part a line through 2 s leaves. That RMS is the floor
a perfect model's residual shows; the second differences that ``noise_floor_deg`` read see
only the white part of the noise, 10-100x below it on a low-pass filtered sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from fes_gym.io import Protocol, measured_samples, true_runs
from fes_gym.swings import FreeSwing, find_free_swings

SETTLE_S = 1.0  # a rest starts this long after the last pulse (the muscle's force has decayed)
PIECE_S = 2.0  # rests are cut into pieces about this long, each less its own line (the slow trend)
MIN_PIECE_S = 1.0
STILL_RATIO = 2.0  # a piece whose RMS about its line exceeds 2x that of the still ones still moves
LOW_HZ = 2.0  # the noise's low-frequency share is its power below this (of the leg's swings, ~1 Hz)
DEAD_FRACTION = 0.25  # a swing has died out where its envelope is below a quarter of the floor (1.5 % of its RMS)
# the autocovariance is solved up to this lag (at most half a piece), beyond it taken as 0: a noise correlated
# longer than this is a drift, and no 2 s rest can tell it from the leg's own slow settling
MAX_LAG_S = 1.0
# rests are read at most every 10 ms: a faster sensor's samples keep its variance and slow colour, and the lags
# to solve for stay ~100 (their cost grows as n^3)
SAMPLE_S = 0.01
CORRELATION_CUT = 0.05  # the correlation time sums the autocorrelation up to its first lag below 0.05 (Sokal)


def noise_floor_deg(angle_deg: np.ndarray) -> float:
    """White measurement noise from second differences (var 6 sigma^2), robust to the motion (median)."""
    d2 = np.diff(np.asarray(angle_deg, float), 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


@dataclass
class RestNoise:
    """The noise measured at rest. rms_deg: its RMS (the floor); lag1_correlation: its autocorrelation one
    sample (dt_s) apart; correlation_time_s: its integrated correlation time (0 for white noise);
    detrended_rms_deg: the raw RMS about the pieces' lines; low_share: the share of its power below ``low_hz``
    (white: 2 low_hz dt); white_deg: the second-difference (white-noise) estimate on the same rests; rest_s:
    seconds of rest used; pieces: (trial, t_start_s, t_end_s) of each."""

    rms_deg: float
    lag1_correlation: float
    correlation_time_s: float
    dt_s: float
    detrended_rms_deg: float
    low_share: float
    low_hz: float
    white_deg: float
    rest_s: float
    pieces: list[tuple[str, float, float]] = field(default_factory=list)

    def floor_nrmsd_pct(self, measured_deg) -> float:
        """Eq. 19's NRMSD (%) that a perfect model would show on a window of the measured angle: the noise's
        RMS over the window's range."""
        span = float(np.ptp(np.asarray(measured_deg, float)))
        return 100.0 * self.rms_deg / span if span > 0 else math.inf

    def to_json(self) -> dict:
        return {"rms_deg": self.rms_deg, "lag1_correlation": self.lag1_correlation,
                "correlation_time_s": self.correlation_time_s,
                "detrended_rms_deg": self.detrended_rms_deg, f"share_below_{self.low_hz:g}_hz": self.low_share,
                "white_deg": self.white_deg, "rest_s": self.rest_s}


def rest_pieces(rec: Protocol, *, settle_s: float = SETTLE_S, piece_s: float = PIECE_S,
                swinging: np.ndarray | None = None) -> list[np.ndarray]:
    """Index arrays of the pieces of the recording's rests (no pulse, settled, measured, contiguous, and
    outside ``swinging``, a mask of the samples where a free swing has not died out)."""
    t = rec.t_s
    stim, last = _last_pulse_s(rec)
    ok = ~stim & (t - last >= settle_s) & measured_samples(rec)
    if swinging is not None:
        ok &= ~swinging
    pieces = []
    for a, b in true_runs(ok):
        length_s = t[b - 1] - t[a]
        n = int(length_s // piece_s) if length_s >= piece_s else int(length_s >= MIN_PIECE_S)
        pieces += [idx for idx in np.array_split(np.arange(a, b), n)] if n else []
    return pieces


def _last_pulse_s(rec: Protocol) -> tuple[np.ndarray, np.ndarray]:
    """Where either muscle has a pulse, and the time of the last pulse at or before each sample (-inf before any)."""
    stim = (rec.pw_q_us > 0) | (rec.pw_h_us > 0)
    return stim, np.maximum.accumulate(np.where(stim, rec.t_s, -math.inf))


def swinging_samples(rec: Protocol, swings: list[FreeSwing], floor_deg: float) -> np.ndarray:
    """True from each swing's release (or the recording's start, for a fall) until its fitted envelope falls
    below DEAD_FRACTION of ``floor_deg``: the leg still moves there, however little."""
    t = rec.t_s
    last = _last_pulse_s(rec)[1]
    out = np.zeros(t.size, bool)
    for s in swings:
        fit = s.measured
        decay_per_s = fit.damping_ratio * 2.0 * math.pi * fit.natural_hz
        ratio = fit.amplitude_deg / (DEAD_FRACTION * floor_deg)
        dead_s = s.t_start_s + (math.log(ratio) / decay_per_s if decay_per_s > 0 else math.inf) if ratio > 1 else 0.0
        release = last[np.searchsorted(t, s.t_start_s)]
        out |= (last == release) & (t <= dead_s)
    return out


@lru_cache(maxsize=64)
def _line_basis(n: int) -> np.ndarray:
    """Q, the orthonormal basis of a line through n evenly spaced samples (M = I - Q Q' removes it)."""
    k = np.arange(n, dtype=float)
    q = np.linalg.qr(np.column_stack([np.ones(n), k - k.mean()]))[0]
    q.flags.writeable = False  # cached: shared by every caller
    return q


def _detrended(y: np.ndarray) -> np.ndarray:
    """y (evenly sampled) less its least-squares line."""
    q = _line_basis(y.size)
    return y - q @ (q.T @ y)


@lru_cache(maxsize=64)
def _bias_rows(n: int, max_lag: int) -> np.ndarray:
    """B[l, k] such that E[sum_i r_i r_(i+l)] = sum_k B[l, k] gamma(k) for r = M e, e of autocovariance gamma:
    the sum of M S_l M's entries at |i - j| = k, S_l the symmetrised lag-l shift, M = I - P, P = Q Q'.
    M S_l M = S_l - S_l P - P S_l + Q (Q' S_l Q) Q', each term O(n^2)."""
    q = _line_basis(n)
    p = q @ q.T
    dist = np.abs(np.subtract.outer(np.arange(n), np.arange(n))).ravel()
    rows = np.zeros((max_lag + 1, max_lag + 1))
    for lag in range(max_lag + 1):
        sp, sq = np.zeros((n, n)), np.zeros_like(q)  # S_l P and S_l Q: rows moved up and down by lag, halved
        sp[: n - lag] += 0.5 * p[lag:]
        sp[lag:] += 0.5 * p[: n - lag]
        sq[: n - lag] += 0.5 * q[lag:]
        sq[lag:] += 0.5 * q[: n - lag]
        x = q @ (q.T @ sq) @ q.T - sp - sp.T
        rows[lag] = np.bincount(dist, x.ravel(), minlength=n)[: max_lag + 1]
        rows[lag, lag] += n - lag  # S_l's own entries
    rows.flags.writeable = False  # cached: shared by every caller
    return rows


def _still(residuals: list[np.ndarray]) -> np.ndarray:
    """True for the pieces that do not move: from the quietest up, each joins while its RMS about its line is
    within STILL_RATIO of the RMS pooled over those already in (a swing not yet died out stands far above)."""
    rms = np.array([math.sqrt(float(np.mean(r**2))) for r in residuals])
    keep = np.zeros(rms.size, bool)
    ss, n = 0.0, 0
    for k in np.argsort(rms):
        if n and rms[k] > STILL_RATIO * math.sqrt(ss / n):
            break
        keep[k] = True
        ss, n = ss + float(residuals[k] @ residuals[k]), n + residuals[k].size
    return keep


def _estimate(found: list[np.ndarray], where: list, dt_s: float, low_hz: float) -> RestNoise | None:
    """The noise of the still pieces among ``found`` (each its residual about its line); None where what they
    hold is no stationary noise."""
    mask = _still(found)
    still = [p for p, keep in zip(found, mask) if keep]
    max_lag = max(1, min(int(round(MAX_LAG_S / dt_s)), min(r.size for r in still) // 2))
    bias = np.zeros((max_lag + 1, max_lag + 1))
    products = np.zeros(max_lag + 1)
    for r in still:
        bias += _bias_rows(r.size, max_lag)
        products += [float(r @ r)] + [float(r[lag:] @ r[:-lag]) for lag in range(1, max_lag + 1)]
    gamma = np.linalg.solve(bias, products)
    # beyond twice the lag where the correlation has died out the estimates are noise: solve again without them
    below = np.flatnonzero(gamma < CORRELATION_CUT * gamma[0])
    cut = max(1, min(max_lag, 2 * int(below[0]))) if below.size else max_lag
    gamma = np.linalg.solve(bias[: cut + 1, : cut + 1], products[: cut + 1])
    if gamma[0] <= 0.0:  # no stationary noise has this: the pieces still move
        return None
    rho = gamma / gamma[0]
    below = np.flatnonzero(rho < CORRELATION_CUT)  # the integrated time sums rho up to where it has died out
    kept = [w for w, keep in zip(where, mask) if keep]
    return RestNoise(rms_deg=math.sqrt(gamma[0]), lag1_correlation=float(rho[1]),
                     correlation_time_s=float(dt_s * (np.sum(rho[:below[0] if below.size else rho.size]) - 0.5)),
                     dt_s=dt_s, detrended_rms_deg=math.sqrt(products[0] / sum(r.size for r in still)),
                     low_share=_low_share(rho, dt_s, low_hz), low_hz=low_hz,
                     white_deg=float(np.median([noise_floor_deg(r) for r in still])),
                     rest_s=sum(b - a for _, a, b in kept), pieces=kept)


def _pieces(recs: list[Protocol], swinging: list[np.ndarray | None], step: int) -> tuple[list, list]:
    """Each rest piece (every step-th sample) less its line, and where it lies."""
    found, where = [], []
    for k, (rec, moving) in enumerate(zip(recs, swinging)):
        for idx in rest_pieces(rec, swinging=moving):
            idx = idx[::step]
            found.append(_detrended(rec.knee_angle_deg[idx]))
            where.append((rec.path or f"recording {k + 1}", float(rec.t_s[idx[0]]), float(rec.t_s[idx[-1]])))
    return found, where


def measure_rest_noise(recordings: Protocol | list[Protocol], *, low_hz: float = LOW_HZ,
                       swings: list[list[FreeSwing]] | None = None) -> RestNoise | None:
    """The noise of one or more recordings (pooled, one sensor) measured on their rests; None with no rest.
    ``swings``: each recording's free swings where already found (``fes_gym.swings.find_free_swings``).

    Two passes: the rests as they are give a first floor; then the samples where a fitted free swing's
    envelope still exceeds a quarter of it are left out and the floor measured again (None where no rest
    remains: the leg never stood still)."""
    recs = [recordings] if isinstance(recordings, Protocol) else list(recordings)
    dt_s, step = _reading_step(recs)
    found, where = _pieces(recs, [None] * len(recs), step)
    if not found:
        return None
    first = _estimate(found, where, dt_s, low_hz)
    floor_deg = first.rms_deg if first else min(math.sqrt(float(np.mean(r**2))) for r in found)
    swings = swings if swings is not None else [find_free_swings(rec).swings for rec in recs]
    moving = [swinging_samples(rec, found_swings, floor_deg) for rec, found_swings in zip(recs, swings)]
    found, where = _pieces(recs, moving, step)
    return _estimate(found, where, dt_s, low_hz) if found else None


def measure_still_noise(rec: Protocol, moving: np.ndarray, *, low_hz: float = LOW_HZ) -> RestNoise | None:
    """The noise of one recording on its rests outside ``moving`` (a mask of the samples where the leg is known
    to move, e.g. where a model of the leg has not come to rest after a release): one pass, no swing search.
    None where no still rest remains."""
    dt_s, step = _reading_step([rec])
    found, where = _pieces([rec], [np.asarray(moving, bool)], step)
    return _estimate(found, where, dt_s, low_hz) if found else None


def reading_interval_s(recordings: list[Protocol]) -> float:
    """The interval (s) at which ``measure_rest_noise`` reads these recordings' rests: ``RestNoise.dt_s``, the lag
    of its ``lag1_correlation`` (identify.json's ``fit.rest_noise`` leaves it out)."""
    return _reading_step(list(recordings))[0]


def _reading_step(recs: list[Protocol]) -> tuple[float, int]:
    """The interval (s) at which rests are read (every step-th sample, ``SAMPLE_S`` or finer), and the step."""
    dt_s = float(np.median(np.concatenate([np.diff(rec.t_s) for rec in recs])))
    step = max(1, int(round(SAMPLE_S / dt_s)))
    return dt_s * step, step


def _low_share(rho: np.ndarray, dt_s: float, low_hz: float) -> float:
    """The share of the power below low_hz of the spectrum 1 + 2 sum_k w_k rho_k cos(2 pi f k dt) (Bartlett
    window w_k), integrated in closed form over [0, low_hz] and [0, 1 / (2 dt)] (where the cosines vanish)."""
    band_hz = min(low_hz, 0.5 / dt_s)
    k = np.arange(1, rho.size)
    w = 1.0 - k / rho.size
    low = band_hz + float(np.sum(w * rho[1:] * np.sin(2.0 * math.pi * band_hz * k * dt_s) / (math.pi * k * dt_s)))
    return float(np.clip(low * 2.0 * dt_s, 0.0, 1.0))
