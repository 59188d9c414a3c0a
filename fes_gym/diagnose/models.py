"""The nominal model run with the diagnosis' effects (SPEC §6) on one recording's stimulation.

An *effect set* maps effect names to their parameters, e.g. ``{"fatigue": {"loss_rate_per_s": 0.02,
"curvature": 1.4, "recovery_per_s": 0.02}}``; each effect of ``fes_gym.diagnose.effects`` turns its
parameters into kernel inputs (a changed leg, a fitness model, a passive torque, a time shift, what the
sensor adds), never into equations. ``simulate_effects`` runs a batch of effect sets with the compiled
kernel of ``_kernels.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fes_gym.diagnose._kernels import PASSIVE_LEN, run_batch
from fes_gym.diagnose.effects import CANDIDATES, KernelInputs
from fes_gym.diagnose.results import EffectSet
from fes_gym.model import LegParams
from fes_gym.model.layout import HAM, MU_MIN
from fes_gym.simulate import initial_state, pulse_commands, substep_s


@dataclass(frozen=True)
class Schedule:
    """A recording's stimulation on the integration grid: one PW per pulse, substeps, sampling."""

    t_s: np.ndarray
    h_s: float
    spp: int
    rec_every: int
    n_steps: int
    pw_q_pulses_us: np.ndarray
    pw_h_pulses_us: np.ndarray


FIT_STEP_S = 1e-2  # 4x SPEC's 2.5 ms RK4: within 0.013 deg of it (< 7 % of the noise), 4x as fast
SCORE_STEP_S = 5e-3  # within 0.003 deg: the step at which fitted models are scored and reported


def schedule(leg: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
             max_step_s: float = FIT_STEP_S) -> Schedule:
    """Pulses at t0 + k/f with the PW in force at that instant, as ``fes_gym.simulate`` delivers them;
    the substep is the largest multiple of the simulator's that stays aligned and <= max_step_s."""
    t = np.asarray(t_s, float)
    dt = (t[-1] - t[0]) / (t.size - 1)
    h = substep_s(leg, dt)
    if max_step_s < h * (1 - 1e-9):
        h /= math.ceil(h / max_step_s - 1e-9)  # any fraction of an aligned step is aligned
    else:
        aligned = [round(s / h) for m in (leg.quadriceps, leg.hamstrings) for s in (m.tau_c_s, m.tau_c_s + m.tau_r_s)]
        aligned += [round(dt / h), round(1.0 / (leg.frequency_hz * h))]
        h *= max(k for k in range(1, int(max_step_s / h + 1e-9) + 1) if all(a % k == 0 for a in aligned))
    rec_every = round(dt / h)
    n_steps = rec_every * (t.size - 1)
    spp = round(1.0 / (leg.frequency_hz * h))
    cq = pulse_commands(t, pw_q_us, 0, n_steps, spp, h)
    ch = pulse_commands(t, pw_h_us, 0, n_steps, spp, h)
    return Schedule(t, h, spp, rec_every, n_steps, cq, ch)


def kernel_inputs(leg: LegParams, effects: EffectSet) -> KernelInputs:
    """The kernel inputs that carry an effect set (each effect changes them in turn)."""
    k = KernelInputs(leg)
    for name, params in effects.items():
        CANDIDATES[name].apply(k, params)
    return k


def simulate_effects(leg: LegParams, sched: Schedule, effect_sets: list[EffectSet],
                     *, gains: np.ndarray | None = None, delay_steps: np.ndarray | None = None,
                     passive: np.ndarray | None = None, p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Knee angle (deg) and quadriceps fitness mu_q at the recording's samples, shape (B, n), one row per
    effect set. ``gains``/``delay_steps``/``passive``/``p`` override the kernel inputs (the generator's forms)."""
    n_b = len(effect_sets)
    n_p = sched.pw_q_pulses_us.size
    ps = np.empty((n_b, len(leg.to_array())))
    pas = np.zeros((n_b, PASSIVE_LEN))
    inputs = [kernel_inputs(leg, eff) for eff in effect_sets]
    for b, k in enumerate(inputs):
        ps[b] = k.leg.to_array(k.fatigue)
        if not k.hamstrings_fatigue:
            ps[b, HAM + MU_MIN] = 1.0  # the hamstrings' fitness stays at 1: only the quadriceps fatigues
        pas[b] = k.passive
    if p is not None:
        ps = np.atleast_2d(p).copy()
    if passive is not None:
        pas = np.zeros((n_b, PASSIVE_LEN))
        given = np.atleast_2d(passive).astype(float)
        pas[:, : given.shape[1]] = given
    g = np.ones((n_b, n_p)) if gains is None else np.ascontiguousarray(np.atleast_2d(gains), float)
    d = np.zeros(n_b, np.int64) if delay_steps is None else np.asarray(delay_steps, np.int64)
    x0 = initial_state(leg, h_s=sched.h_s).x
    n_rec = sched.t_s.size
    out = np.empty((n_b, n_rec, 2))
    run_batch(x0, sched.pw_q_pulses_us, sched.pw_h_pulses_us, g, d, sched.n_steps, sched.h_s, sched.spp,
              ps, pas, sched.rec_every, out)
    theta = np.degrees(out[:, :, 0])
    for b, k in enumerate(inputs):
        if k.delay_s:
            theta[b] = delayed(sched.t_s, theta[b], k.delay_s)
        for sensor in k.sensor_deg:
            theta[b] += sensor(sched.t_s)
    return theta, out[:, :, 1]


def delayed(t_s: np.ndarray, theta_deg: np.ndarray, delay_s: float) -> np.ndarray:
    """The response to the whole stimulation arriving delay_s later: the model starts at rest and is
    time-invariant, so the angle is the nominal one shifted (continuous in the delay, unlike the pulse grid)."""
    return np.interp(t_s - delay_s, t_s, theta_deg, left=theta_deg[0])

