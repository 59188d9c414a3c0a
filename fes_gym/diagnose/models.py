"""The nominal model run with the diagnosis' effects (SPEC §6) on one recording's stimulation.

An *effect set* maps effect names to their parameters, e.g. ``{"fatigue": {"loss_rate_per_s": 0.02,
"curvature": 1.4, "recovery_per_s": 0.02}}``; each effect of ``fes_gym.diagnose.effects`` turns its
parameters into kernel inputs (a changed leg, a fitness model, a passive torque, a time shift, what the
sensor adds, per-pulse capacity factors), never into equations. ``simulate_effects`` runs a batch of effect
sets with the simulator's compiled kernel (``fes_gym.kernels``, whose optional inputs carry what the nominal
model leaves out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fes_gym.diagnose.effects import CANDIDATES, KernelInputs
from fes_gym.diagnose.results import EffectSet
from fes_gym.grid import Grid, make_grid
from fes_gym.kernels import DELAY_H_S, DELAY_Q_S, MU_FLOOR, NOMINAL_EXTRA, PASSIVE, TERMS, rk4_batch
from fes_gym.model import LegParams
from fes_gym.model.equations import recruitment
from fes_gym.model.layout import FC_H, FC_Q, HAM, MU_MIN, MU_Q, OMEGA, QUAD, THETA
from fes_gym.model.passive import PASSIVE_LEN
from fes_gym.simulator import initial_state

RECORDED = np.array([THETA, MU_Q])  # the kernel's columns the diagnosis reads


@dataclass(frozen=True)
class Schedule:
    """A recording's stimulation on the integration grid: one PW per pulse of the grid."""

    t_s: np.ndarray
    grid: Grid
    pw_q_pulses_us: np.ndarray
    pw_h_pulses_us: np.ndarray

    @property
    def h_s(self) -> float:
        """The longest substep (the step of a uniform grid): a delay of n steps is n x h_s."""
        return float(self.grid.h_s.max())


FIT_STEP_S = 1e-2  # 4x SPEC's 2.5 ms RK4: within 0.013 deg of it (< 7 % of the noise), 4x as fast
SCORE_STEP_S = 5e-3  # within 0.003 deg: the step at which fitted models are scored and reported


def schedule(leg: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
             max_step_s: float = FIT_STEP_S, t0_ns: int = 0) -> Schedule:
    """Pulses at k/f from the first sample with the PW in force at that instant, as ``fes_gym.simulator``
    delivers them, on the simulator's grid with substeps <= max_step_s. ``t0_ns``: where the first sample
    lies on the simulation clock (a later chunk of a recording)."""
    grid = make_grid(leg, t_s, t0_ns=t0_ns, max_substep_s=max_step_s)
    return Schedule(np.asarray(t_s, float), grid, *grid.pulse_commands(pw_q_us, pw_h_us))


def kernel_inputs(leg: LegParams, effects: EffectSet) -> KernelInputs:
    """The kernel inputs that carry an effect set (each effect changes them in turn)."""
    k = KernelInputs(leg)
    for name, params in effects.items():
        CANDIDATES[name].apply(k, params)
    return k


def delivered_activation_s(leg: LegParams, pw_q_pulses_us: np.ndarray, before_s: float = 0.0) -> np.ndarray:
    """The stimulation delivered to the quadriceps after each pulse (s of full recruitment): ``before_s``
    delivered earlier plus the sum of alpha x (tau_c + tau_r / 2), alpha on ``leg``'s recruitment curve (pass
    the leg as the effects leave it: a moved curve recruits other fibres)."""
    p = leg.to_array()
    q = leg.quadriceps
    a = np.array([recruitment(pw, p, QUAD) for pw in pw_q_pulses_us])
    return before_s + np.cumsum(a * (q.tau_c_s + 0.5 * q.tau_r_s))


def _pulse_gains(inputs: list[KernelInputs], pw_q_pulses_us: np.ndarray,
                 delivered_before_s: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Per set, the product of its effects' per-pulse quadriceps gains (``KernelInputs.pulse_gains``), shape
    (B, n_pulses), on the stimulation delivered from ``delivered_before_s`` (per set; None: 0) on, and what each
    set has delivered by its last pulse; (None, delivered_before_s) when no set has any."""
    if not any(k.pulse_gains for k in inputs):
        return None, delivered_before_s
    gains = np.ones((len(inputs), pw_q_pulses_us.size))
    delivered_end_s = np.zeros(len(inputs)) if delivered_before_s is None else delivered_before_s.copy()
    for b, k in enumerate(inputs):
        if k.pulse_gains:
            delivered_s = delivered_activation_s(k.leg, pw_q_pulses_us, delivered_end_s[b])
            for pulse_gain in k.pulse_gains:
                gains[b] *= pulse_gain(k.leg, pw_q_pulses_us, delivered_s)
            if delivered_s.size:
                delivered_end_s[b] = delivered_s[-1]
    return gains, delivered_end_s


def _pulse_torques(inputs: list[KernelInputs], pw_q_pulses_us: np.ndarray, states_before: list | None = None
                   ) -> tuple[np.ndarray | None, list | None]:
    """Per set, the sum of its effects' per-pulse joint torques (``KernelInputs.pulse_torques``), shape
    (B, n_pulses), from each effect's state ``states_before`` (per set, per effect; None: the recording's start),
    and the states after the last pulse; (None, states_before) when no set has any."""
    if not any(k.pulse_torques for k in inputs):
        return None, states_before
    torques = np.zeros((len(inputs), pw_q_pulses_us.size))
    states_after = []
    for b, k in enumerate(inputs):
        before = states_before[b] if states_before else [None] * len(k.pulse_torques)
        after = []
        for pulse_torque, state in zip(k.pulse_torques, before):
            torque, state = pulse_torque(k.leg, pw_q_pulses_us, state)
            torques[b] += torque
            after.append(state)
        states_after.append(after)
    return torques, states_after


def _gain_array(n_b: int, n_pulses: int, *quadriceps: np.ndarray | None, torques_nm: np.ndarray | None = None
                ) -> np.ndarray | None:
    """The kernel's ``gain`` (B, n_pulses, 2, or 3 with ``torques_nm`` (B, n_pulses) as its joint torque): the
    product of the given quadriceps gains (each (B, n_pulses) or broadcast to it), the hamstrings' 1; None (the
    nominal code) when none is given."""
    given = [g for g in quadriceps if g is not None]
    if not given and torques_nm is None:
        return None
    g = np.ones((n_b, n_pulses, 2 if torques_nm is None else 3))
    for q in given:
        g[:, :, 0] *= np.atleast_2d(q)
    if torques_nm is not None:
        g[:, :, 2] = np.atleast_2d(torques_nm)
    return g


def _kernel_arrays(leg: LegParams, inputs: list[KernelInputs]) -> tuple[np.ndarray, np.ndarray]:
    """Per effect set, the flat parameters and the kernel's ``extra`` vector: its passive torque, and the
    fitness held >= 0 (a fatigue of curvature < 1, its floor below 0, stops at 0: never a negative capacity)."""
    ps = np.empty((len(inputs), len(leg.to_array())))
    extra = np.tile(NOMINAL_EXTRA, (len(inputs), 1))
    extra[:, MU_FLOOR] = 0.0
    for b, k in enumerate(inputs):
        ps[b] = k.leg.to_array(k.fatigue)
        if not k.hamstrings_fatigue:
            ps[b, HAM + MU_MIN] = 1.0  # the hamstrings' fitness stays at 1: only the quadriceps fatigues
        extra[b, PASSIVE: PASSIVE + PASSIVE_LEN] = k.passive
    return ps, extra


def _run(leg: LegParams, sched: Schedule, effect_sets: list[EffectSet], cols: np.ndarray, *,
         gains: np.ndarray | None = None, delay_steps: np.ndarray | None = None, passive: np.ndarray | None = None,
         p: np.ndarray | None = None, terms: np.ndarray | None = None, torques_nm: np.ndarray | None = None
         ) -> tuple[np.ndarray, list[KernelInputs]]:
    """The kernel's columns ``cols`` at the recording's samples, shape (B, n, cols.size), and each set's inputs."""
    n_b = len(effect_sets)
    inputs = [kernel_inputs(leg, eff) for eff in effect_sets]
    ps, extra = _kernel_arrays(leg, inputs)
    if p is not None:
        ps = np.atleast_2d(p).copy()
    if passive is not None:
        extra[:, PASSIVE: PASSIVE + PASSIVE_LEN] = 0.0
        given = np.atleast_2d(passive).astype(float)
        extra[:, PASSIVE: PASSIVE + given.shape[1]] = given
    if terms is not None:
        given = np.atleast_2d(terms).astype(float)
        extra[:, TERMS: TERMS + given.shape[1]] = given
    if delay_steps is not None:
        extra[:, DELAY_Q_S] = extra[:, DELAY_H_S] = np.asarray(delay_steps, float) * sched.h_s
    if torques_nm is None:
        torques_nm = _pulse_torques(inputs, sched.pw_q_pulses_us)[0]
    g = _gain_array(n_b, sched.pw_q_pulses_us.size, gains, _pulse_gains(inputs, sched.pw_q_pulses_us)[0],
                    torques_nm=torques_nm)
    grid = sched.grid
    out = np.empty((n_b, sched.t_s.size, cols.size))
    pw_q, pw_h = (np.tile(pw, (n_b, 1)) for pw in (sched.pw_q_pulses_us, sched.pw_h_pulses_us))
    rk4_batch(np.tile(initial_state(leg).x, (n_b, 1)), np.full((n_b, 2), -1.0), np.zeros((n_b, 2)), grid.t_s,
              grid.h_s, grid.pulse_t_s, pw_q, pw_h, ps, g, extra, grid.rec_at, cols, out)
    return out, inputs


def simulate_effects(leg: LegParams, sched: Schedule, effect_sets: list[EffectSet], **overrides) -> tuple[
        np.ndarray, np.ndarray]:
    """Knee angle (deg) and quadriceps fitness mu_q at the recording's samples, shape (B, n), one row per
    effect set, from the simulator's kernel (``fes_gym.kernels``). ``overrides``: ``gains`` (quadriceps, per
    pulse) / ``torques_nm`` (a joint torque toward flexion per pulse) / ``delay_steps`` (both muscles, in steps of
    ``sched.h_s``) / ``passive`` / ``p`` override the kernel
    inputs (the generator's forms); ``terms`` (B, <= N_TERMS x TERM_LEN) adds joint torque terms
    (``fes_gym.model.terms``)."""
    out, inputs = _run(leg, sched, effect_sets, RECORDED, **overrides)
    return _angles(sched.t_s, out, inputs), out[:, :, 1]


def _angles(t_s: np.ndarray, out: np.ndarray, inputs: list[KernelInputs]) -> np.ndarray:
    """Knee angles (deg) from the kernel's recorded columns, each set's delay and sensor terms applied."""
    theta = np.degrees(out[:, :, 0])
    for b, k in enumerate(inputs):
        if k.delay_s:
            theta[b] = delayed(t_s, theta[b], k.delay_s)
        for sensor in k.sensor_deg:
            theta[b] += sensor(t_s)
    return theta


def simulate_effects_streamed(leg: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
                              effect_sets: list[EffectSet], chunk_samples: int,
                              max_step_s: float = SCORE_STEP_S) -> tuple[np.ndarray, np.ndarray]:
    """``simulate_effects`` over a long recording, integrated chunk by chunk (``chunk_samples`` samples each),
    the kernel's state carried from one chunk to the next: the integration grid held at any time is one
    chunk's, not the recording's. Same answer as one run over the whole grid (same pulses, same boundaries), but
    for per-pulse gains: a chunk starts at full capacity, so the drive of a pulse that runs past a chunk's end (at
    most tau_c + tau_r, once a chunk) is not scaled by its gain."""
    t = np.asarray(t_s, float)
    inputs = [kernel_inputs(leg, eff) for eff in effect_sets]
    ps, extra = _kernel_arrays(leg, inputs)
    n_b = len(effect_sets)
    x, since_s, alpha = np.tile(initial_state(leg).x, (n_b, 1)), np.full((n_b, 2), -1.0), np.zeros((n_b, 2))
    out = np.empty((n_b, t.size, RECORDED.size))
    t0_ns = 0
    delivered_s = None  # per set, the stimulation delivered by the previous chunks (for per-pulse gains)
    tones = None  # per set, the state of each per-pulse torque after the previous chunks
    for a in range(0, t.size - 1, max(1, chunk_samples)):
        b = min(a + max(1, chunk_samples), t.size - 1) + 1
        sched = schedule(leg, t[a:b], pw_q_us[a:b], pw_h_us[a:b], max_step_s, t0_ns)
        g = sched.grid
        pw_q, pw_h = (np.tile(pw, (n_b, 1)) for pw in (sched.pw_q_pulses_us, sched.pw_h_pulses_us))
        part = np.empty((n_b, b - a, RECORDED.size))
        pulse_gains, delivered_s = _pulse_gains(inputs, sched.pw_q_pulses_us, delivered_s)
        torques_nm, tones = _pulse_torques(inputs, sched.pw_q_pulses_us, tones)
        gains = _gain_array(n_b, sched.pw_q_pulses_us.size, pulse_gains, torques_nm=torques_nm)
        rk4_batch(x, since_s, alpha, g.t_s, g.h_s, g.pulse_t_s, pw_q, pw_h, ps, gains, extra, g.rec_at, RECORDED, part)
        out[:, a:b] = part  # the first row is the previous chunk's last: the same state
        t0_ns += g.duration_ns
    return _angles(t, out, inputs), out[:, :, 1]


JOINT_COLUMNS = np.array([THETA, OMEGA, FC_Q, FC_H])


def joint_states(leg: LegParams, sched: Schedule, effects: EffectSet) -> tuple[np.ndarray, KernelInputs]:
    """The model's knee angle (rad), velocity (rad/s) and both muscles' forces Fc (N) at the samples, shape
    (n, 4), shifted as a whole by the set's delay if any (what the sensor adds left out), and its inputs."""
    out, inputs = _run(leg, sched, [effects], JOINT_COLUMNS)
    states = out[0]
    if inputs[0].delay_s:
        states = np.column_stack([delayed(sched.t_s, c, inputs[0].delay_s) for c in states.T])
    return states, inputs[0]


def delayed(t_s: np.ndarray, theta_deg: np.ndarray, delay_s: float) -> np.ndarray:
    """The response to the whole stimulation arriving delay_s later: the model starts at rest and is
    time-invariant, so the angle is the nominal one shifted (continuous in the delay, unlike the pulse grid)."""
    return np.interp(t_s - delay_s, t_s, theta_deg, left=theta_deg[0])

