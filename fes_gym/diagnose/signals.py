"""The recording's own noise floor and the time windows where a residual stands above it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from fes_gym.io import Protocol
from fes_gym.noise import DEAD_FRACTION, RestNoise, measure_still_noise

BAND_HZ_FRAC = (0.08, 0.18)  # of fs: above the movement (< 3 Hz), where a 30 Hz anti-noise filter is still flat
WINDOW_LOWPASS_HZ = 2.0  # the effects change the angle on the time scale of a contraction
WINDOW_START_SIGMA = 4.0  # a window opens where the smoothed residual exceeds 4 sigma of smoothed noise
WINDOW_FALSE_RATE = 0.01  # (or more on long recordings: noise alone opens a window in 1 % of them) ...
WINDOW_HOLD_SIGMA = 2.0  # ... and extends while it stays above 2 sigma
WINDOW_MERGE_S = 0.3
WINDOW_MIN_S = 0.1


@dataclass(frozen=True)
class NoiseFloor:
    """Measurement noise estimated from the residual's high-frequency band (assumed flat there)."""

    rms_deg: float  # the noise RMS in the recording (what a perfect model would leave)
    white_deg: float  # std of white noise with the same low-frequency density: the unit of chi^2
    level_deg2_per_hz: float  # one-sided power spectral density in the band
    fs_hz: float

    def smoothed_deg(self, cutoff_hz: float) -> float:
        """Std of the noise after ``lowpass(.., cutoff_hz)``."""
        return float(np.sqrt(self.level_deg2_per_hz * self.smoothed_bandwidth_hz(cutoff_hz)))

    def smoothed_bandwidth_hz(self, cutoff_hz: float) -> float:
        """Noise-equivalent bandwidth of ``lowpass(.., cutoff_hz)`` (filtfilt: |H|^4)."""
        b, a = signal.butter(2, cutoff_hz / (0.5 * self.fs_hz))
        f, h = signal.freqz(b, a, worN=4096, fs=self.fs_hz)
        return float(np.trapezoid(np.abs(h) ** 4, f))


def noise_floor(residual_deg: np.ndarray, fs_hz: float, stim_hz: float = 20.0) -> NoiseFloor:
    """Median spectral level in the band; below it the level is extrapolated flat (the movement lives
    there), above it the measured spectrum counts (it shows any anti-noise filter's roll-off)."""
    x = signal.detrend(np.asarray(residual_deg, float))
    f, pxx = signal.welch(x, fs=fs_hz, nperseg=min(256, max(32, x.size // 4)))
    near_stim = np.zeros(f.size, bool)
    for k in range(1, int(0.5 * fs_hz / stim_hz) + 1):  # pulse-rate ripple lines are not noise
        near_stim |= np.abs(f - k * stim_hz) < 1.6
    band = (f >= BAND_HZ_FRAC[0] * fs_hz) & (f <= BAND_HZ_FRAC[1] * fs_hz) & ~near_stim
    level = float(np.median(pxx[band]))
    use = np.where((f < BAND_HZ_FRAC[0] * fs_hz) | (near_stim & (f <= BAND_HZ_FRAC[1] * fs_hz)), level, pxx)
    df = f[1] - f[0]
    rms = float(np.sqrt(np.sum(use) * df))
    return NoiseFloor(rms, float(np.sqrt(level * 0.5 * fs_hz)), level, fs_hz)


def lowpass(x: np.ndarray, fs_hz: float, cutoff_hz: float = WINDOW_LOWPASS_HZ) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth with Gustafsson's edges (no end transients).

    The edges' least squares is set up on the first and last ``irlen`` samples, beyond which the filter's impulse
    response has fallen below 1e-300 of its start (80 s at 2 Hz): the same solution up to rounding, without the
    matrices of the signal's length it builds otherwise (some 20 arrays: 0.5 GB for 10 hours at 100 Hz). A
    signal up to 2 x ``irlen`` long is filtered whole, as without it."""
    b, a = signal.butter(2, cutoff_hz / (0.5 * fs_hz))
    irlen = int(np.ceil(np.log(np.finfo(float).tiny) / np.log(np.abs(np.roots(a)).max())))
    return signal.filtfilt(b, a, x, method="gust", irlen=irlen)


def windows(t_s: np.ndarray, residual_deg: np.ndarray, noise: NoiseFloor) -> list[list[float]]:
    """[start, end] (s) of the stretches where the smoothed residual stands above the noise (hysteresis)."""
    z = np.abs(lowpass(residual_deg, noise.fs_hz))
    s = noise.smoothed_deg(WINDOW_LOWPASS_HZ)
    # the smoothed noise has about 2 x bandwidth independent values per second: ask of its largest
    # excursion over the recording what WINDOW_FALSE_RATE allows (two-sided), never less than 4 sigma
    looks = max(1.0, 2.0 * noise.smoothed_bandwidth_hz(WINDOW_LOWPASS_HZ) * (t_s[-1] - t_s[0]))
    start = max(WINDOW_START_SIGMA, float(stats.norm.isf(WINDOW_FALSE_RATE / (2.0 * looks))))
    hold = np.concatenate(([False], z > WINDOW_HOLD_SIGMA * s, [False]))
    edges = np.flatnonzero(np.diff(hold.astype(int)))
    out: list[list[float]] = []
    for i0, i1 in zip(edges[::2], edges[1::2]):
        if np.any(z[i0:i1] > start * s):
            a, b = float(t_s[i0]), float(t_s[i1 - 1])
            if out and a - out[-1][1] < WINDOW_MERGE_S:
                out[-1][1] = b
            else:
                out.append([a, b])
    return [[round(a, 3), round(b, 3)] for a, b in out if b - a >= WINDOW_MIN_S]


SENSOR_FILTER = (4, 30.0)  # SPEC/seed: the measured angle is low-passed by a 4th-order 30 Hz Butterworth
# how it may have been applied: (Butterworth order designed, passes); one pass lags by its group delay
FILTER_KINDS = {"none": (0, 0), "causal": (4, 1), "zero_phase": (4, 2),
                "zero_phase_2x2": (2, 2),  # a 2nd-order design run forward and back ("4th-order zero-lag")
                "causal_2nd_order": (2, 1)}
SHAPE_BAND_HZ = (12.0, 34.0)  # above the movement; below where a 2-decimal CSV's rounding noise shows


def _gain(kind: str, f: np.ndarray, fs_hz: float) -> np.ndarray:
    order, passes = FILTER_KINDS[kind]
    if passes == 0:
        return np.ones(f.size)
    b, a = signal.butter(order, SENSOR_FILTER[1] / (0.5 * fs_hz))
    _, h = signal.freqz(b, a, worN=f, fs=fs_hz)
    return np.abs(h) ** (2 * passes)


def sensor_filter(residual_deg: np.ndarray, fs_hz: float, stim_hz: float = 20.0) -> tuple[str, float]:
    """How the anti-noise filter was applied, read off the shape of the noise spectrum between 12 and
    34 Hz: the kind of ``FILTER_KINDS`` whose power gain, up to a level, fits the measured log-spectrum
    best ('unknown' when the sampling is too slow to tell). Returns the kind and the RMS misfit (dB)."""
    fc = SENSOR_FILTER[1]
    if fc + 6.0 >= 0.5 * fs_hz:
        return "unknown", float("nan")
    x = signal.detrend(np.asarray(residual_deg, float))
    f, pxx = signal.welch(x, fs=fs_hz, nperseg=min(256, max(32, x.size // 4)))
    near_stim = np.zeros(f.size, bool)
    for k in range(1, int(0.5 * fs_hz / stim_hz) + 1):  # pulse-rate ripple and its sidebands are not noise
        near_stim |= np.abs(f - k * stim_hz) < 2.5
    band = (f >= SHAPE_BAND_HZ[0]) & (f <= min(SHAPE_BAND_HZ[1], 0.5 * fs_hz - 2.0)) & ~near_stim & (pxx > 0)
    if band.sum() < 8:
        return "unknown", float("nan")
    logp = 10.0 * np.log10(pxx[band])
    misfit = {}
    for kind in FILTER_KINDS:
        d = logp - 10.0 * np.log10(np.maximum(_gain(kind, f[band], fs_hz), 1e-12))
        misfit[kind] = float(np.sqrt(np.mean((d - d.mean()) ** 2)))
    best = min(misfit, key=misfit.get)
    return best, misfit[best]


def filter_lag_s(kind: str, fs_hz: float) -> float:
    """Low-frequency group delay (s) the measurement chain adds when filtered as ``kind`` (0 if none)."""
    if kind not in FILTER_KINDS or FILTER_KINDS[kind][1] != 1:
        return 0.0
    return causal_lag_s(fs_hz, FILTER_KINDS[kind][0])


def causal_lag_s(fs_hz: float, order: int = SENSOR_FILTER[0]) -> float:
    """Low-frequency group delay (s) of the anti-noise filter applied causally (0 if it cannot exist)."""
    fc = SENSOR_FILTER[1]
    if fc >= 0.5 * fs_hz:
        return 0.0
    b, a = signal.butter(order, fc / (0.5 * fs_hz))
    _, gd = signal.group_delay((b, a), w=[1.0], fs=fs_hz)
    return float(gd[0]) / fs_hz


REST_AFTER_S = 1.0  # a sample this long after the last pulse of either muscle is at rest


def slow_noise_ratio(t_s: np.ndarray, residual_deg: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
                     noise: NoiseFloor) -> float:
    """How much more slow (below 2 Hz) residual the rests hold than white noise at the band's level would
    leave, after a straight line through them (a sensor's zero and drift) is taken off: about 1 for white
    sensor noise, more for low-frequency (coloured) noise. 1 when the rests are too short to tell."""
    stim = (np.asarray(pw_q_us) > 0) | (np.asarray(pw_h_us) > 0)
    k = int(round(REST_AFTER_S * noise.fs_hz))
    rest = ~(np.convolve(stim.astype(float), np.ones(k + 1))[: stim.size] > 0)
    if rest.sum() < max(5.0 * noise.fs_hz, 0.1 * rest.size):
        return 1.0
    slow = lowpass(np.asarray(residual_deg, float), noise.fs_hz)[rest]
    t = np.asarray(t_s, float)[rest]
    slow = slow - np.polyval(np.polyfit(t, slow, 1), t)
    return float(np.std(slow)) / max(noise.smoothed_deg(WINDOW_LOWPASS_HZ), 1e-12)


@dataclass(frozen=True)
class SensorFloor:
    """What the sensor alone leaves in a perfect model's residual, as the diagnosis judges structure against it.

    ``band``: the high-band estimate from the residual over the whole recording (white at the band's level);
    ``slow_noise_factor``: how much more slow residual the residual's rests hold than that white noise leaves,
    where that is taken as the sensor's (coloured noise: ``slow_noise_ratio``), else 1; ``rest``: the noise the
    raw angle shows where the leg is still (``fes_gym.noise``, colour included), None where no rest is still.
    The floor is the largest of what these say."""

    band: NoiseFloor
    rest: RestNoise | None
    slow_noise_factor: float = 1.0

    def slow_deg(self) -> float:
        """The floor of the residual's part below WINDOW_LOWPASS_HZ."""
        at_rest = self.rest.rms_deg * math.sqrt(self.rest.low_share) if self.rest else 0.0
        return max(self.band.smoothed_deg(WINDOW_LOWPASS_HZ) * self.slow_noise_factor, at_rest)

    @property
    def rms_deg(self) -> float:
        """The floor's RMS: the band's white noise with its slow part raised to ``slow_deg``, or the rest's RMS."""
        white_slow = self.band.smoothed_deg(WINDOW_LOWPASS_HZ)
        coloured = math.sqrt(self.band.rms_deg**2 + max(0.0, self.slow_deg() ** 2 - white_slow**2))
        return max(coloured, self.rest.rms_deg if self.rest else 0.0)


def sensor_floor(t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray, measured_deg: np.ndarray,
                 model_deg: np.ndarray, band: NoiseFloor, slow_noise_factor: float = 1.0) -> SensorFloor:
    """The sensor's floor, its rest part measured on the recording's still rests: no pulse, settled, and where
    the model's leg (``model_deg``, starting at rest) is back within DEAD_FRACTION of the band's noise of its rest
    angle, so that a swing after a release, or the slow settling the model shows, is not taken for noise."""
    moving = np.abs(np.asarray(model_deg, float) - float(model_deg[0])) > DEAD_FRACTION * band.rms_deg
    rec = Protocol(np.asarray(t_s, float), np.asarray(pw_q_us, float), np.asarray(pw_h_us, float),
                   np.asarray(measured_deg, float))
    return SensorFloor(band, measure_still_noise(rec, moving), slow_noise_factor)
