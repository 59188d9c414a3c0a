"""What makes a plan fast without changing it: forward differences only where asked, the recruitment
integrals in one residual per sample, and the on/off probe's re-fits on the QR factors of the Jacobian."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from fes_gym import criteria
from fes_gym.model.muscles import with_muscle_model
from fes_gym.simulator import initial_state
from fes_gym.subjects import load_subject
from fes_gym.synthesis import strategies as S
from fes_gym.synthesis.problem import QUADRICEPS, PatternModel, pattern_model, trapezoid_weights_s
from fes_gym.synthesis.pulses import _at_the_edge, switch_gains, threshold_z


@pytest.fixture(scope="module")
def leg():
    return load_subject("S6L")


def _pattern(model, rng):
    z = rng.uniform(0.0, 1.0, model.n_vars)
    z[rng.uniform(size=z.size) < 0.3] = 0.0
    return z


def test_a_jacobian_in_some_columns_is_those_columns_of_the_full_one(leg, rng):
    model = PatternModel(leg, 12, 0.25)
    z = _pattern(model, rng)
    full = model.evaluate(z)
    theta_full = full.perturbed.theta_deg.copy()
    cols = z > 0.0
    part = model.evaluate(z, columns=cols)
    assert part.perturbed.theta_deg.shape[0] == cols.sum() and np.array_equal(part.dz, full.dz[cols])
    assert np.array_equal(part.perturbed.theta_deg, theta_full[cols])
    later = model.evaluate(z, with_gradient=False)
    model.evaluate(rng.uniform(0, 1, model.n_vars))  # the model's buffers move on; the evaluation keeps its own
    model.perturb(later, columns=cols)
    assert np.array_equal(later.perturbed.theta_deg, theta_full[cols])


@pytest.mark.parametrize("muscle_model", [None, "ding"])
def test_one_residual_per_sample_gives_the_same_recruitment_integrals(leg, rng, muscle_model):
    """Every run of rows ``alpha_rows`` joins holds one value in the nominal and every perturbed rollout, also
    from a start off the pulse period's phase (an MPC re-plan), so Eq. 11's alpha terms are the same sums."""
    leg = leg if muscle_model is None else with_muscle_model(leg, muscle_model)
    for n, sample_s, muscles, t_ns in ((24, 0.25, (QUADRICEPS,), 0), (6, 0.2, (0, 1), 0), (6, 0.2, (0, 1), 13_000_000)):
        model = pattern_model(leg, n, sample_s, muscles=muscles)
        if t_ns:
            state = initial_state(leg)
            state.t_ns = t_ns
            model.set_state(state)
        ev = model.evaluate(_pattern(model, rng))
        rows, w = model.alpha_rows
        assert rows.size == n + (t_ns > 0) and w.sum() == pytest.approx(model.duration_s)  # + the rows before a pulse
        ends = np.r_[rows, model.n_rows]
        for traj in (ev.nominal, ev.perturbed):
            for alpha in (traj.alpha_q, traj.alpha_h):
                for k in range(rows.size):
                    run = alpha[..., ends[k]:ends[k + 1]]
                    assert np.array_equal(run, np.broadcast_to(run[..., :1], run.shape))
                full = alpha**2 @ trapezoid_weights_s(model.n_rows)
                assert np.allclose(alpha[..., rows] ** 2 @ w, full, rtol=1e-13, atol=1e-15)
        ref = np.linspace(90.0, 60.0, model.n_rows)
        f_full = np.sum(S.tracking_residuals(ev.perturbed, ref, S.WEIGHTINGS[2]) ** 2, axis=-1)
        f_rows = np.sum(S.tracking_residuals(ev.perturbed, ref, S.WEIGHTINGS[2], model.alpha_rows) ** 2, axis=-1)
        np.testing.assert_allclose(f_rows, f_full, rtol=1e-12)


def test_refits_on_the_qr_factors_are_the_full_least_squares(leg):
    """``switch_gains``' re-fitted merits (n_on rows) against bounded least squares on every residual (m rows)."""
    model = PatternModel(leg, 8, 0.5, muscles=(QUADRICEPS,))
    ref = criteria.quintic(model.t_s, 0.5, 3.0, 90.0, 80.0)
    ref[model.t_s > 3.0] = 80.0
    residuals = lambda traj: S.tracking_residuals(traj, ref, S.WEIGHTINGS[1])  # noqa: E731
    z_min = threshold_z(model)
    z = np.array([0.0, z_min, 0.3, 0.2, z_min * 1.2, 0.0, 0.25, 0.0])
    m, kept, refitted = switch_gains(model, z, z_min, residuals)
    switched = np.where(z > 0, 0.0, z_min)
    probe = model.evaluate(z, dz=switched - z)
    r_switched = residuals(probe.perturbed)
    ev = model.evaluate(z)
    jac = ev.jacobian(residuals(ev.nominal), residuals(ev.perturbed))
    edge = np.flatnonzero(_at_the_edge(model, z, z_min))
    assert edge.size >= 3
    for b in edge:
        free = z > 0.0
        free[b] = False
        fit = lsq_linear(jac[:, free], -r_switched[b], bounds=(z_min - z[free], 1.0 - z[free]), method="bvls")
        assert refitted[b] == pytest.approx(max(kept[b], m - 2.0 * fit.cost), rel=1e-9, abs=1e-12 * m)
