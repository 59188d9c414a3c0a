"""Pulses a stimulator would deliver: each PW sample at 0 (not delivered) or at PW >= the leg's PW_min.

Eq. 3 recruits c1 / (1 + exp(c2 c3)), about 1.8 %, for any PW > 0, so an optimiser left alone buys
small torques with pulses of a few us that cost almost nothing in Eqs. 11 and 13 (and recruit nothing
in a real muscle). Whether a sample is delivered is a discrete choice; it is made inside the
optimisation by an active set, so that every constraint of the continuous problem still holds:

1. the continuous problem with every sample in [0, PW_max] (the paper's problem, from its 10 % start);
2. each sample on where step 1 gave at least PW_min / 2, else off (the nearer of 0 and PW_min);
3. the continuous problem over the on samples only, each bounded below by PW_min, the off ones at 0;
4. one batch of rollouts tries every single switch (an off sample to PW_min, an on one to 0) with the
   other samples kept, and bounded linear least squares on the Jacobian (the solver's last, else a
   second batch) predicts each switch's merit once the other on samples are re-fitted. The set of all
   kept-others switches that help, then the MAX_TRIED single switches that promise most, are re-solved
   (3) in turn; the first that lowers the merit is kept (else the best kept-others switch, if one
   helps). This repeats until no switch is predicted to help, or ``max_rounds``. The result is a local
   optimum of the on/off choice: no single switch lowers the merit with the others kept, nor is
   predicted to once they are re-fitted (a prediction, checked by a re-solve for the few most promising).

Variables are z = PW / PW_max as in ``problem.PatternModel``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from fes_gym.synthesis.problem import PatternModel, Trajectories

PW_WRITTEN_DECIMALS = 2  # patterns are written to 0.01 us: PW_min is rounded up to it
SWITCH_REL_TOL = 1e-6  # a switch must lower the merit by this fraction of it (rollouts are exact: no noise)
MAX_TRIED = 3  # single switches re-solved per round (by default), those predicted to help most


def threshold_z(model: PatternModel) -> float:
    """PW_min / PW_max, with PW_min rounded up to the written resolution (a written pulse is never below it)."""
    scale = 10.0**PW_WRITTEN_DECIMALS
    return math.ceil(model.leg.pw_min_us * scale - 1e-9) / scale / model.pw_max_us


@dataclass
class OnOff:
    """Which samples are delivered (``on``, one flag per variable) and the lowest z of a delivered one.

    A solver sees only the on samples (``sub`` vectors); ``full`` puts them back with the off ones at 0.
    """

    on: np.ndarray
    z_min: float

    @classmethod
    def everything(cls, n_vars: int) -> "OnOff":
        """Every sample free in [0, 1]: the continuous problem."""
        return cls(np.ones(n_vars, bool), 0.0)

    @property
    def n_on(self) -> int:
        return int(self.on.sum())

    def full(self, sub: np.ndarray) -> np.ndarray:
        z = np.zeros(self.on.size)
        z[self.on] = sub
        return z

    def sub(self, z: np.ndarray) -> np.ndarray:
        """The on samples of z, moved into [z_min, 1]."""
        return np.clip(np.asarray(z, float)[self.on], self.z_min, 1.0)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(self.n_on, self.z_min), np.ones(self.n_on)

    def restrict(self, fun: Callable) -> Callable:
        """fun(z) of the full vector as a function of the on samples."""
        return lambda sub: fun(self.full(sub))


# solve(onoff, z_start) -> (z, converged, message): the continuous problem over onoff's samples
Solve = Callable[[OnOff, np.ndarray], tuple[np.ndarray, bool, str]]
# residuals(trajectories) -> (..., m), one row per rollout: the merit is their sum of squares
Residuals = Callable[[Trajectories], np.ndarray]
# jacobian(z, on) -> (m, n_on): the Jacobian of the residuals at z in the variables of the mask ``on`` only
Jacobian = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class ActiveSetResult:
    """The delivered pattern (z, every sample 0 or >= z_min) and how the on/off search went.

    ``converged``: the last continuous solve converged; ``rounds``: switch batches run; ``switches``:
    samples switched by them; ``merit``: the merit of z; ``message``: the last solver's message."""

    z: np.ndarray
    converged: bool
    message: str
    merit: float
    rounds: int = 0
    switches: int = 0
    n_batches: int = 0

    def summary(self) -> dict:
        return {"on_off_rounds": self.rounds, "on_off_switches": self.switches,
                "delivered_samples": int(np.count_nonzero(self.z > 0))}


def switch_gains(model: PatternModel, z: np.ndarray, z_min: float, residuals: Residuals,
                 jacobian: Jacobian | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """Merit of z and how much each single switch (off -> PW_min, on -> 0) lowers it: with every other
    sample kept (exact, one batch of rollouts) and with the other on samples re-fitted within their
    bounds (predicted by bounded linear least squares on the forward-difference Jacobian in the on samples:
    ``jacobian(z, on)``, the solver's last one, else a second batch)."""
    on = z > 0.0
    switched = np.where(on, 0.0, z_min)
    probe = model.evaluate(z, dz=switched - z)
    r0, r_switched = residuals(probe.nominal), residuals(probe.perturbed)
    m = float(r0 @ r0)
    kept = m - np.sum(r_switched**2, axis=-1)
    if jacobian is None:
        ev = model.evaluate(z, columns=on)
        jac = ev.jacobian(r0, residuals(ev.perturbed))
    else:
        jac = jacobian(z, on)
    refitted = kept.copy()
    edge = np.flatnonzero(_at_the_edge(model, z, z_min))
    if edge.size and on.any():
        refitted[edge] = m - _refitted_merits(jac, on, z, z_min, r_switched[edge], edge)
    return m, kept, np.maximum(kept, refitted)


def _refitted_merits(jac: np.ndarray, on: np.ndarray, z: np.ndarray, z_min: float, r: np.ndarray,
                     edge: np.ndarray) -> np.ndarray:
    """For each switch b of ``edge`` (its residuals r[i]): min ||r[i] + J dz||^2 over the on samples but b,
    within their bounds. On J = QR it is ||Q^T r[i] + R dz||^2 plus the part of r[i] outside J's range: the
    same bounded least squares in n_on rows instead of m, one factorisation for every switch."""
    q, rq = np.linalg.qr(jac)
    c = r @ q
    out = np.sum(r**2, axis=-1)  # what is left when no sample is free to re-fit
    outside = out - np.sum(c**2, axis=-1)
    var = np.flatnonzero(on)  # column k of jac is variable var[k]
    for i, b in enumerate(edge):
        free = var != b
        if free.any():
            zf = z[var[free]]
            fit = lsq_linear(rq[:, free], -c[i], bounds=(z_min - zf, 1.0 - zf), method="bvls")
            out[i] = 2.0 * float(fit.cost) + outside[i]
    return out


def _at_the_edge(model: PatternModel, z: np.ndarray, z_min: float) -> np.ndarray:
    """Samples whose switch the re-fit is predicted for: on ones below 2 PW_min, and off ones within one
    sample of an on sample of any muscle (a switch deep inside a rest, or of a strong pulse, is not made
    up for by re-fitting the others: their kept-others probe stands)."""
    on = (z > 0.0).reshape(-1, model.n_samples)
    active = on.any(axis=0)
    near = active.copy()
    near[1:] |= active[:-1]
    near[:-1] |= active[1:]
    weak = (z < 2.0 * z_min).reshape(on.shape)
    return ((on & weak) | (~on & near[None, :])).ravel()


def _moves(on: np.ndarray, kept: np.ndarray, refitted: np.ndarray, tol: float, max_tried: int) -> list[np.ndarray]:
    """On/off sets to try, most promising first: every switch that helps with the others kept, then
    the ``max_tried`` single switches predicted to help most once the others are re-fitted."""
    moves = [on ^ (kept > tol)] if kept.max() > tol else []
    for b in np.argsort(-refitted)[:max_tried]:
        if refitted[b] > tol:
            single = on.copy()
            single[b] = not single[b]
            moves.append(single)
    return moves


def deliverable(model: PatternModel, z_relaxed: np.ndarray, solve: Solve, residuals: Residuals, *,
                jacobian: Jacobian | None = None, max_rounds: int = 8, max_tried: int = MAX_TRIED) -> ActiveSetResult:
    """Steps 2-4 of the module docstring, from the continuous solution ``z_relaxed``; the merit is the
    sum of squares of ``residuals`` (``jacobian``: theirs, as the solver evaluated it, so that a probe reuses
    the solver's last Jacobian). After ``max_rounds`` the last pattern is the result, unprobed."""
    z_min = threshold_z(model)
    onoff = OnOff(np.asarray(z_relaxed) >= 0.5 * z_min, z_min)
    z, converged, message = solve(onoff, z_relaxed)
    out = ActiveSetResult(z, converged, message, math.inf)
    while converged and np.all(np.isfinite(z)):
        if out.rounds >= max_rounds:
            r = residuals(model.evaluate(z, with_gradient=False).nominal)
            out.z, out.merit, out.converged, out.message = z, float(r @ r), converged, message
            break
        m, kept, refitted = switch_gains(model, z, z_min, residuals, jacobian)
        out.n_batches += 1 if jacobian is not None else 2  # the solver's Jacobian is counted where it was made
        out.z, out.merit, out.converged, out.message = z, m, converged, message
        tol = SWITCH_REL_TOL * abs(m)
        if refitted.max() <= tol:
            break
        out.rounds += 1
        for on in _moves(onoff.on, kept, refitted, tol, max_tried):
            z_new, ok, msg = solve(OnOff(on, z_min), np.where(on, np.maximum(z, z_min), 0.0))
            r = residuals(model.evaluate(z_new, with_gradient=False).nominal) if ok else None
            if r is not None and float(r @ r) < m - tol:
                out.switches += int(np.sum(on != onoff.on))
                onoff, z, converged, message = OnOff(on, z_min), z_new, ok, msg
                break
        else:
            if kept.max() <= tol:
                break
            best = int(np.argmax(kept))  # the best single switch, whose merit the batch already gave
            onoff.on[best] = not onoff.on[best]
            z = np.where(onoff.on, np.maximum(z, z_min), 0.0)
            out.switches += 1
    return out


def least_squares_on(solver: Callable, onoff: OnOff, z_start: np.ndarray, residuals: Callable,
                     jacobian: Jacobian, **kwargs) -> tuple[np.ndarray, object | None]:
    """``solver`` (scipy.optimize.least_squares or a stand-in) over the on samples of ``onoff``, within
    its bounds; returns the full z and the solver's result (None when no sample is on: nothing to solve)."""
    if onoff.n_on == 0:
        return onoff.full(np.zeros(0)), None
    res = solver(onoff.restrict(residuals), onoff.sub(z_start), jac=lambda sub: jacobian(onoff.full(sub), onoff.on),
                 bounds=onoff.bounds(), **kwargs)
    return onoff.full(np.clip(res.x, onoff.z_min, 1.0) if np.all(np.isfinite(res.x)) else res.x), res
