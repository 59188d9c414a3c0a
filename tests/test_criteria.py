"""Criteria (Eqs. 15-17, 19) and the SPEC 4 references."""

import numpy as np
import pytest

from fes_gym.criteria import (
    e_art,
    e_mus,
    mean_r_co,
    nrmsd,
    quintic_reference,
    r_co,
    repetitive_amplitude_deg,
    repetitive_reference,
)


def test_quintic_boundary_conditions():
    t = np.linspace(0, 5, 5001)
    ref = quintic_reference(t)
    assert ref[0] == 90.0 and ref[-1] == pytest.approx(30.0)
    v = np.gradient(ref, t)
    assert abs(v[0]) < 1e-3 and abs(v[-1]) < 1e-3
    assert ref[2500] == pytest.approx(60.0)
    assert np.all(np.diff(ref) <= 0)
    assert v.min() == pytest.approx(-60 * 15 / 8 / 5, rel=1e-3)  # peak speed 1.875 * range / T


def test_repetitive_reference_shape():
    t = np.arange(0, 26.0, 0.01)
    ref = repetitive_reference(t, 40.0)
    at = lambda s: ref[int(round(s / 0.01))]  # noqa: E731
    assert at(0.5) == 90 and at(4.0) == pytest.approx(50) and at(5.0) == 50 and at(8.0) == pytest.approx(90)
    assert at(8.5) == 90 and at(13.0) == 50 and at(22.0) == 50 and at(25.0) == 90
    assert ref.min() == pytest.approx(50.0)
    assert repetitive_amplitude_deg("S9R") == 25.0 and repetitive_amplitude_deg("S6L") == 40.0


def test_energy_and_cocontraction():
    t = np.linspace(0, 2, 201)
    tq = np.full_like(t, 3.0)
    th = np.full_like(t, 1.0)
    assert e_art(t, tq, th, np.full_like(t, 0.5)) == pytest.approx(1.0)  # |1 - 3| * 0.5 W
    assert e_mus(t, np.full_like(t, 0.5), np.full_like(t, 0.5)) == pytest.approx(0.5)
    np.testing.assert_allclose(r_co(tq, th), 0.5)
    assert r_co([0.0], [0.0])[0] == 0.0  # SPEC: 0 where Tq + Th = 0
    assert r_co([2.0], [2.0])[0] == 1.0
    assert mean_r_co(t, tq, np.zeros_like(t)) == 0.0


def test_cocontraction_never_below_zero_for_the_integrators_negative_torque():
    # the fast path's force undershoots 0 by a few N as it decays (-7 N at Fcm 5000 N): a muscle only pulls
    np.testing.assert_allclose(r_co([-0.1, 1.0, 2.0, -3.0], [1.0, 1.0, -0.5, -1.0]), [0.0, 1.0, 0.0, 0.0])
    t = np.linspace(0, 1, 11)
    assert mean_r_co(t, np.full_like(t, -0.2), np.full_like(t, 1.0)) == 0.0


def test_nrmsd_percent_of_reference_range():
    ref = np.array([90.0, 60.0, 30.0])
    assert nrmsd(ref + 6.0, ref) == pytest.approx(10.0)
    with pytest.raises(ValueError):
        nrmsd(ref, np.ones(3))


def test_r_co_now_is_eq17_of_r_co_at_one_instant():
    from fes_gym.criteria import r_co_now

    rng = np.random.default_rng(3)
    tq, th = rng.uniform(-7.0, 60.0, 200), rng.uniform(-7.0, 60.0, 200)  # negative: RK4 undershoot of a decay
    now = np.array([r_co_now(a, b) for a, b in zip(tq, th)])
    np.testing.assert_allclose(now, r_co(tq, th), rtol=0, atol=1e-15)
    assert now.min() >= 0.0 and now.max() <= 1.0 and r_co_now(-1.0, 5.0) == 0.0 and r_co_now(0.0, 0.0) == 0.0
