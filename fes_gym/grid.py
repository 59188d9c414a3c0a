"""Where the integrator steps: one ``Grid`` per stretch of simulation, built by ``make_grid`` for every caller.

Pulses are delivered at t_k = k/f on the simulation clock (SPEC 1-2; k counts from the initial state).
A grid's boundaries are the union of the sample times, the pulse instants and each pulse's Pi_c
breakpoints (tau_c and tau_c + tau_r after it, per muscle, and after each muscle's delay if any); each gap
is cut into equal substeps no longer than ``max_substep_s``. Within a step Pi_c is then one polynomial
piece, so RK4 keeps its order at any stimulation frequency: at 20 Hz with 10 ms samples every boundary
is a multiple of 10 ms and the grid is the uniform 10 ms one; at 33.3 Hz the steps are uneven.

Times are held as whole nanoseconds on the simulation clock, so that pulses, samples and breakpoints
that coincide are one boundary, and a long simulation's clock does not drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from fes_gym.model import LegParams

# pulse-aligned RK4 at 10 ms: <= 0.016 deg from LSODA on random protocols (tests, bench); 5 ms gives 0.003 deg
# at half the speed
MAX_SUBSTEP_S = 10e-3
NS_PER_S = 1_000_000_000
GRID_BYTES_PER_NODE = 64  # the grid's arrays and sort temporaries, per node
MAX_GRID_BYTES = 4 * 2**30  # one simulation's grid at most 4 GiB: a 1-hour 1 kHz recording needs ~0.1 GiB


@dataclass(frozen=True)
class Grid:
    """The integration steps of one stretch of simulation.

    Fields (times in s from the grid's start unless named ``_ns``):

    - ``t0_ns``: the start on the simulation clock (ns since the initial state).
    - ``t_s``: (n_steps + 1,) step boundaries; ``t_s[0] = 0``.
    - ``h_s``: (n_steps,) step lengths.
    - ``sample_ns``, ``sample_step``: (n_samples,) each sample's time (ns from the start) and boundary index.
    - ``rec_at``: (n_steps + 1,) the sample row recorded at each boundary, -1 where none.
    - ``pulse_ns``, ``pulse_t_s``: (n_pulses,) the pulse instants in [start, end), ns and s from the start.
    - ``first_pulse``: k of pulse 0 (pulse j is the simulation's pulse first_pulse + j).
    """

    t0_ns: int
    t_s: np.ndarray
    h_s: np.ndarray
    sample_ns: np.ndarray
    sample_step: np.ndarray
    rec_at: np.ndarray
    pulse_ns: np.ndarray
    pulse_t_s: np.ndarray
    first_pulse: int

    @property
    def n_steps(self) -> int:
        return self.h_s.size

    @property
    def n_pulses(self) -> int:
        return self.pulse_ns.size

    @property
    def duration_ns(self) -> int:
        return int(self.sample_ns[-1])

    def pulse_commands(self, *pw_us) -> tuple[np.ndarray, ...]:
        """PW of each pulse from PW per sample, for each array given: the command in force at the pulse,
        i.e. the last sample at or before it."""
        idx = np.searchsorted(self.sample_ns, self.pulse_ns, side="right") - 1
        return tuple(np.asarray(pw, float)[idx] for pw in pw_us)


def pulse_ns(k: np.ndarray, frequency_hz: float) -> np.ndarray:
    """Instants of pulses k (ns on the simulation clock): t_k = k / f, to the nearest ns."""
    return np.round(np.asarray(k, np.float64) * (NS_PER_S / frequency_hz)).astype(np.int64)


def _breakpoint_offsets_ns(leg: LegParams, delay_s) -> np.ndarray:
    """Offsets after a pulse where some muscle's Pi_c changes piece (delivery, tau_c, tau_c + tau_r)."""
    offs = [0.0]
    for m, d in zip((leg.quadriceps, leg.hamstrings), delay_s):
        offs += [d, d + m.tau_c_s, d + m.tau_c_s + m.tau_r_s]
    return np.unique(np.round(np.asarray(offs) * NS_PER_S).astype(np.int64))


@njit(cache=True)
def _substeps(marks_ns, samples_ns, max_substep_ns):
    """Boundary times (s), step lengths (s), the step of each sample and the sample row at each boundary
    (-1: none), from the sorted marks (duplicates allowed, the samples among them), each gap between two
    distinct marks cut into equal substeps <= max_substep_ns. Compiled: a long protocol has 10^4 marks."""
    n_steps = 0
    prev = marks_ns[0]
    for v in marks_ns[1:]:
        if v != prev:
            n_steps += max(1, math.ceil((v - prev) / max_substep_ns - 1e-9))
            prev = v
    t_steps = np.empty(n_steps + 1)
    h = np.empty(n_steps)
    sample_step = np.empty(samples_ns.size, np.int64)
    rec_at = np.full(n_steps + 1, -1, np.int64)
    i = 0
    r = 0
    prev = marks_ns[0]
    for v in marks_ns[1:]:
        if v == prev:
            continue
        n = max(1, math.ceil((v - prev) / max_substep_ns - 1e-9))
        step = (v - prev) * 1e-9 / n
        if samples_ns[r] == prev:
            sample_step[r] = i
            rec_at[i] = r
            r += 1
        for k in range(n):
            t_steps[i + k] = prev * 1e-9 + k * step
            h[i + k] = step
        i += n
        prev = v
    t_steps[i] = prev * 1e-9
    sample_step[r] = i
    rec_at[i] = r
    return t_steps, h, sample_step, rec_at


def _check_grid_size(leg: LegParams, duration_s: float, n_samples: int, max_substep_s: float) -> None:
    """Refuse, before allocating, a protocol whose grid could not fit (e.g. a last time of 1e12 s)."""
    per_s = leg.frequency_hz * (len(_breakpoint_offsets_ns(leg, (0.0, 0.0))) + 1) + 1.0 / max(max_substep_s, 1e-6)
    need_bytes = (duration_s * per_s + n_samples) * GRID_BYTES_PER_NODE
    if not need_bytes <= MAX_GRID_BYTES:
        raise ValueError(f"a protocol of {duration_s:g} s would need about {need_bytes / 2**30:.3g} GiB for its "
                         f"integration grid (limit {MAX_GRID_BYTES / 2**30:g} GiB): split it into shorter protocols")


def make_grid(leg: LegParams, sample_t_s, *, t0_ns: int = 0, max_substep_s: float = MAX_SUBSTEP_S,
              delay_s: tuple[float, float] = (0.0, 0.0)) -> Grid:
    """The grid from the first of ``sample_t_s`` (which lies at ``t0_ns`` on the simulation clock) to the last.

    ``sample_t_s``: strictly increasing times (s) at which the state is recorded (a protocol's samples,
    a control interval's two ends); ``delay_s``: each muscle's electromechanical delay, whose delayed
    pulses and breakpoints become boundaries too.
    """
    t = np.asarray(sample_t_s, float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ValueError("sample times must be at least two finite values")
    _check_grid_size(leg, float(t[-1] - t[0]), t.size, max_substep_s)
    samples = np.round((t - t[0]) * NS_PER_S).astype(np.int64)
    if np.any(np.diff(samples) <= 0):
        raise ValueError("sample times must increase strictly (by at least 1 ns)")
    if not max_substep_s > 0:
        raise ValueError(f"max_substep_s must be > 0, got {max_substep_s!r}")
    f = leg.frequency_hz
    end = int(samples[-1])
    offs = _breakpoint_offsets_ns(leg, delay_s)
    k_lo = max(0, math.floor((t0_ns - offs[-1]) * f / NS_PER_S) - 1)
    k = np.arange(k_lo, math.ceil((t0_ns + end) * f / NS_PER_S) + 2)
    pulses = pulse_ns(k, f) - t0_ns
    in_run = (pulses >= 0) & (pulses < end)
    marks = (pulses[:, None] + offs[None, :]).ravel()
    # timsort merges the two sorted runs (samples; pulse marks, sorted while every offset < the period)
    marks = np.sort(np.concatenate((samples, marks[(marks > 0) & (marks < end)])), kind="stable")
    t_steps, h, sample_step, rec_at = _substeps(marks, samples, max_substep_s * NS_PER_S)
    return Grid(int(t0_ns), t_steps, h, samples, sample_step, rec_at, pulses[in_run], pulses[in_run] * 1e-9,
                int(k[in_run][0]) if in_run.any() else int(k[-1]))
