"""Compiled rollouts for pattern synthesis: a checkpointed nominal run and its batched perturbations.

A PW sample only acts from its own start time on, so a forward difference for sample s restarts from
the nominal state checkpointed at the start of s: on average half a rollout per variable. Both
kernels advance with ``fes_gym.kernels.rk4_run``; no equation is written here.
"""

import numpy as np
from numba import njit, prange

from fes_gym.kernels import rk4_run


@njit(cache=True)
def rollout_checkpoints(x0, since0, alpha0, pulses_q, pulses_h, h, spp, p, rec_every, seg_steps,
                        n_seg, rec, cx, csince, calpha):
    """Nominal rollout over ``n_seg`` segments of ``seg_steps`` substeps from a pulse-aligned start.

    Fills rec (n_seg * seg_rows + 1, N_REC) and the state at each segment start (cx, csince, calpha).
    """
    x = x0.copy()
    since = since0.copy()
    alpha = alpha0.copy()
    seg_rows = seg_steps // rec_every
    pps = seg_steps // spp
    for s in range(n_seg):
        cx[s] = x
        csince[s] = since
        calpha[s] = alpha
        rk4_run(x, since, alpha, s * seg_steps, seg_steps, pulses_q[s * pps:], pulses_h[s * pps:], h, spp,
                p, rec_every, rec[s * seg_rows:(s + 1) * seg_rows + 1])


@njit(cache=True, parallel=True)
def perturbed_rollouts(cx, csince, calpha, pulses_q, pulses_h, var_muscle, var_seg, var_delta, h, spp, p,
                       rec_every, seg_steps, n_seg, rec_nom, out):
    """One rollout per variable b: PW of muscle var_muscle[b] (0 quadriceps, 1 hamstrings) raised by
    var_delta[b] us over segment var_seg[b]; rows before that segment are the nominal ones. Parallel."""
    seg_rows = seg_steps // rec_every
    pps = seg_steps // spp
    for b in prange(var_seg.size):
        s = var_seg[b]
        x = cx[s].copy()
        since = csince[s].copy()
        alpha = calpha[s].copy()
        pq = pulses_q[s * pps:].copy()
        ph = pulses_h[s * pps:].copy()
        if var_muscle[b] == 0:
            pq[:pps] += var_delta[b]
        else:
            ph[:pps] += var_delta[b]
        r0 = s * seg_rows
        out[b, :r0] = rec_nom[:r0]
        rk4_run(x, since, alpha, s * seg_steps, (n_seg - s) * seg_steps, pq, ph, h, spp, p, rec_every,
                out[b, r0:])
