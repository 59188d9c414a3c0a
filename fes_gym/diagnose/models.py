"""The candidate physics of the diagnosis (SPEC 6), each a small extension of the nominal model.

An *effect set* maps effect names to their parameters, e.g. ``{"fatigue": {"loss_rate_per_s": 0.02, "curvature": 1.4, "recovery_per_s": 0.02}}``.
``simulate_effects`` runs a batch of effect sets on one recording's stimulation with the compiled
kernel of ``_kernels.py``; parameters change the leg through ``dataclasses.replace`` or the flat
parameter array, never the equations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fes_gym.diagnose._kernels import PASSIVE_LEN, PASSIVE_MIX, run_batch
from fes_gym.model import FatigueParams, LegParams
from fes_gym.model.layout import HAM, MU_MIN
from fes_gym.simulate import initial_state, pulse_commands, substep_s

EffectSet = dict[str, dict[str, float]]


@dataclass(frozen=True)
class Candidate:
    """One SPEC 6 effect as a fit: parameter names (with units), bounds and a coarse start grid;
    ``choice`` names a 0/1 form switch that is tried both ways only when the hamstrings are stimulated
    (1 is SPEC's form), and then counts as one more parameter. ``shape`` names a continuous parameter
    whose two sides of ``shape_split`` are distinct families of forms, which a local fit moves within but
    seldom across: the best start on each side is polished when the grid leaves it close to the best
    (``shape_start_ratio``)."""

    effect: str
    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    grid: tuple[tuple[float, ...], ...]
    choice: str = ""
    shape: str = ""
    shape_split: float = 0.0  # where ``shape`` passes from one family of forms to the other
    shape_start_ratio: float = 1.5  # the other family's best start is polished within this x the best start's SSR


CANDIDATES = {
    c.effect: c
    for c in (
        Candidate("force_capacity_shift", ("fcm_factor", "kcm_ratio"), (0.2, 0.25), (5.0, 4.0),
                  ((0.3, 0.5, 0.7, 0.85, 1.15, 1.4, 2.0, 3.0, 4.0), (1.0,))),
        # the threshold moves; the slope of the curve (c2) may change with it
        Candidate("recruitment_shift", ("threshold_shift_us", "slope_factor"), (-150.0, 0.4), (150.0, 2.5),
                  ((-120.0, -80.0, -45.0, -20.0, 20.0, 45.0, 80.0, 120.0), (1.0,))),
        # SPEC's fitness, mu' = -r0 (1 - c (1 - mu)) a + (1 - mu)(1 - a) rec: r0 the share of capacity lost per
        # s of full activation at first, c the curvature (0: a straight, linear loss; 1: toward a floor at 0;
        # c > 1: toward the floor 1 - 1/c, SPEC's mu_min, with T_fat = 1 / (c r0)); a recovery rate that
        # may be 0; hamstrings fatigue too (1) or not (0). Below c = 1 (no floor reached) and above (a floor)
        # are two families of forms, and the fit is started in each
        Candidate("fatigue", ("loss_rate_per_s", "curvature", "recovery_per_s"), (0.0, 0.0, 0.0), (0.3, 10.0, 0.2),
                  ((0.003, 0.008, 0.02, 0.05, 0.12), (0.0, 2.0), (0.02, 0.001)), choice="hamstrings",
                  shape="curvature", shape_split=1.0, shape_start_ratio=math.inf),  # both, always (cheap)
        Candidate("potentiation", ("t_pot_s", "mu_max", "t_rec_s"), (3.0, 1.02, 5.0), (900.0, 4.0, 5000.0),
                  ((10.0, 25.0, 60.0, 150.0, 400.0), (1.3, 2.0), (50.0, 1000.0))),
        Candidate("electromechanical_delay", ("delay_ms",), (0.0,), (300.0,),
                  ((15.0, 35.0, 60.0, 100.0, 150.0, 220.0),)),
        # shape: a symmetric cubic (-1, no linear part at rest, width unused), symmetric sinh (0) or acting
        # toward full extension only (1: exponential), mixed in between
        Candidate("passive_stiffness", ("torque_at_60deg_nm", "width_rad", "shape"), (0.0, 0.12, -1.0), (25.0, 2.0, 1.0),
                  ((0.5, 1.5, 3.0, 6.0, 12.0), (0.25, 0.6), (-1.0, 0.0, 1.0)), shape="shape"),
    )
}
EFFECTS = ("none", *CANDIDATES)
# fatigue and potentiation both act on the same fitness state: never fitted together
EXCLUSIVE = {frozenset(("fatigue", "potentiation"))}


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


MIN_CURVATURE = 1e-9  # c = 0 runs as 1e-9: the loss rate is then r0 (1 - 1e-9 (1 - mu)), linear to 1e-9


def spec_fatigue(loss_rate_per_s: float, curvature: float) -> tuple[float, float]:
    """SPEC's (mu_min, T_fat) for a loss rate r0 and curvature c: mu_min = 1 - 1/c, T_fat = 1 / (c r0), so that
    (mu_min - mu) / T_fat = -r0 (1 - c (1 - mu)); c = 0 (a linear loss) as a floor far below 0, never reached."""
    c = max(curvature, MIN_CURVATURE)
    return 1.0 - 1.0 / c, 1.0 / (c * max(loss_rate_per_s, 1e-12))


def leg_for(leg: LegParams, effects: EffectSet) -> tuple[LegParams, FatigueParams | None]:
    """The leg and fitness model that carry the parameter-change effects of an effect set."""
    q = leg.quadriceps
    if "force_capacity_shift" in effects:
        e = effects["force_capacity_shift"]
        # Kcm follows Fcm (SPEC 3: Kcm = 10 Fcm / Lc0) unless kcm_ratio says the stiffness moved otherwise
        q = replace(q, fcm_n=q.fcm_n * e["fcm_factor"], kcm_per_fcm=q.kcm_per_fcm * e.get("kcm_ratio", 1.0))
    if "recruitment_shift" in effects:
        e = effects["recruitment_shift"]
        q = replace(q, c3=q.c3 + e["threshold_shift_us"] / leg.pw_scale_us, c2=q.c2 * e.get("slope_factor", 1.0))
    fat = None
    if "fatigue" in effects:
        e = effects["fatigue"]
        fat = FatigueParams(*spec_fatigue(e["loss_rate_per_s"], e["curvature"]), t_rec_s=1.0 / max(e["recovery_per_s"], 1e-12))
    if "potentiation" in effects:
        # SPEC's fitness equation with a ceiling above 1: capacity climbs while stimulated, decays at rest
        e = effects["potentiation"]
        fat = FatigueParams(mu_min=e["mu_max"], t_fat_s=e["t_pot_s"], t_rec_s=e["t_rec_s"])
    return replace(leg, quadriceps=q), fat


def simulate_effects(leg: LegParams, sched: Schedule, effect_sets: list[EffectSet],
                     *, gains: np.ndarray | None = None, delay_steps: np.ndarray | None = None,
                     passive: np.ndarray | None = None, p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Knee angle (deg) and quadriceps fitness mu_q at the recording's samples, shape (B, n), one row per
    effect set. ``gains``/``delay_steps``/``passive``/``p`` override the kernel inputs (the generator's forms)."""
    n_b = len(effect_sets)
    n_p = sched.pw_q_pulses_us.size
    ps = np.empty((n_b, len(leg.to_array())))
    pas = np.zeros((n_b, PASSIVE_LEN))
    for b, eff in enumerate(effect_sets):
        eleg, fat = leg_for(leg, eff)
        ps[b] = eleg.to_array(fat)
        if eff.get("fatigue", {}).get("hamstrings", 1.0) == 0.0:
            ps[b, HAM + MU_MIN] = 1.0  # the hamstrings' fitness stays at 1: only the quadriceps fatigues
        if "passive_stiffness" in eff:
            e = eff["passive_stiffness"]
            pas[b] = (PASSIVE_MIX, e["torque_at_60deg_nm"], e["width_rad"], e.get("shape", 0.0))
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
    for b, eff in enumerate(effect_sets):
        if "electromechanical_delay" in eff:
            theta[b] = delayed(sched.t_s, theta[b], eff["electromechanical_delay"]["delay_ms"] * 1e-3)
    return theta, out[:, :, 1]


def delayed(t_s: np.ndarray, theta_deg: np.ndarray, delay_s: float) -> np.ndarray:
    """The response to the whole stimulation arriving delay_s later: the model starts at rest and is
    time-invariant, so the angle is the nominal one shifted (continuous in the delay, unlike the pulse grid)."""
    return np.interp(t_s - delay_s, t_s, theta_deg, left=theta_deg[0])

