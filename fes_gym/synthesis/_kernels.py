"""Compiled rollouts for pattern synthesis: a checkpointed nominal run and its batched perturbations.

A PW sample only acts from its own start time on, so a forward difference for sample s restarts from
the nominal state checkpointed at the start of s: on average half a rollout per variable. Both
kernels advance with ``fes_gym.kernels.rk4_core`` on the pattern's grid; no equation is written here.
"""

from numba import njit, prange

from fes_gym.kernels import REC_ALL, rk4_core


@njit(cache=True)
def rollout_checkpoints(x0, since0, alpha0, pulses_q, pulses_h, t_s, h_s, pulse_t_s, p, rec_at, seg_step, rec,
                        cx, csince, calpha):
    """Nominal rollout over the segments that start at grid steps ``seg_step`` (n_seg + 1 boundaries).

    Fills rec (n_rows, N_REC) and the state at each segment start (cx, csince, calpha).
    """
    x = x0.copy()
    since = since0.copy()
    alpha = alpha0.copy()
    for s in range(seg_step.size - 1):
        cx[s] = x
        csince[s] = since
        calpha[s] = alpha
        rk4_core(x, since, alpha, t_s, h_s, seg_step[s], seg_step[s + 1], pulse_t_s, pulses_q, pulses_h, p, None,
                 None, rec_at, REC_ALL, rec)


@njit(cache=True, parallel=True)
def perturbed_rollouts(cx, csince, calpha, pulses_q, pulses_h, var_muscle, var_seg, var_delta, t_s, h_s, pulse_t_s,
                       p, rec_at, seg_step, seg_pulse, seg_row, rec_nom, out):
    """One rollout per variable b: PW of muscle var_muscle[b] (0 quadriceps, 1 hamstrings) raised by
    var_delta[b] us over segment var_seg[b] (pulses seg_pulse[s] .. seg_pulse[s + 1] - 1, rows from
    seg_row[s]); rows before that segment are the nominal ones. Parallel."""
    n_seg = seg_step.size - 1
    for b in prange(var_seg.size):
        s = var_seg[b]
        x = cx[s].copy()
        since = csince[s].copy()
        alpha = calpha[s].copy()
        pq = pulses_q.copy()
        ph = pulses_h.copy()
        if var_muscle[b] == 0:
            pq[seg_pulse[s]:seg_pulse[s + 1]] += var_delta[b]
        else:
            ph[seg_pulse[s]:seg_pulse[s + 1]] += var_delta[b]
        r0 = seg_row[s]
        out[b, :r0] = rec_nom[:r0]
        rk4_core(x, since, alpha, t_s, h_s, seg_step[s], seg_step[n_seg], pulse_t_s, pq, ph, p, None,
                 None, rec_at, REC_ALL, out[b])
