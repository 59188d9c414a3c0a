"""The stimulation threshold PW_min: its default from Eq. 3, the leg key, and the on/off choice made
inside the optimisation (fes_gym/synthesis/pulses.py) rather than by rounding a solution after."""

import numpy as np
import pytest

from fes_gym import criteria
from fes_gym.io import read_protocol
from fes_gym.model.equations import recruitment
from fes_gym.subjects import SubjectError, load_subject
from fes_gym.synthesis import strategies as S
from fes_gym.synthesis.problem import QUADRICEPS, PatternModel
from fes_gym.synthesis.pulses import OnOff, deliverable, threshold_z
from fes_gym.synthesize import main as synthesize_main


def _leg_file(tmp_path, extra=""):
    path = tmp_path / "leg.toml"
    path.write_text(f'name = "T"\nmass_kg = 50.0\nheight_m = 1.69\n{extra}\n'
                    "[quadriceps]\nfcm_first_n = 270.0\nfcm_updated_n = 270.0\n")
    return path


def test_default_threshold_recruits_five_percent():
    leg = load_subject("S6L")
    p = leg.to_array()
    assert leg.pw_min_us == pytest.approx(420.0 * (0.5 - np.log(19.0) / 8.0))  # Eq. 3 solved for alpha = 0.05
    assert recruitment(leg.pw_min_us, p, 0) == pytest.approx(0.05)
    assert recruitment(1.0, p, 0) > 0.018  # why a threshold is needed: any PW > 0 recruits ~1.8 %


def test_threshold_is_a_leg_key(tmp_path):
    assert load_subject(_leg_file(tmp_path, "pw_min_us = 80.0")).pw_min_us == 80.0
    steeper = _leg_file(tmp_path, "pw_scale_us = 300.0")
    assert load_subject(steeper).pw_min_us == pytest.approx(300.0 * (0.5 - np.log(19.0) / 8.0))
    with pytest.raises(SubjectError, match="pw_min_us' = 500: must be below pw_max_us = 420"):
        load_subject(_leg_file(tmp_path, "pw_min_us = 500.0"))
    with pytest.raises(SubjectError, match="pw_min_us' = -1"):
        load_subject(_leg_file(tmp_path, "pw_min_us = -1.0"))


def test_threshold_rounds_up_to_the_written_resolution():
    model = PatternModel(load_subject("S6L"), 4, 0.25)
    assert threshold_z(model) * 420.0 == pytest.approx(55.42)


def _small_problem():
    """Quadriceps only, 8 samples of 0.5 s, a 6 deg lift: its continuous optimum uses sub-threshold PW."""
    leg = load_subject("S6L")
    model = PatternModel(leg, 8, 0.5, muscles=(QUADRICEPS,))
    ref = criteria.quintic(model.t_s, 0.5, 3.0, 90.0, 84.0)
    ref[model.t_s > 3.0] = 84.0
    cache = S._Cached(model)
    solve = S._tracking_solve(cache, ref, S.WEIGHTINGS[1], "gauss-newton", 200, [])
    return leg, model, ref, solve


def test_the_on_off_choice_is_optimised_not_rounded():
    leg, model, ref, solve = _small_problem()
    z_relaxed, ok, _ = solve(OnOff.everything(model.n_vars), np.full(model.n_vars, 0.1))
    pw = z_relaxed * 420.0
    assert ok and np.any((pw > 1.0) & (pw < leg.pw_min_us))  # the problem needs the choice
    merit = lambda traj: S.tracking_cost(traj, ref, S.WEIGHTINGS[1])  # noqa: E731
    active = deliverable(model, z_relaxed, solve, lambda traj: S.tracking_residuals(traj, ref, S.WEIGHTINGS[1]))
    z_min = threshold_z(model)
    assert active.converged and np.all((active.z == 0) | (active.z >= z_min))
    assert active.merit == pytest.approx(float(merit(model.evaluate(active.z, with_gradient=False).nominal)))
    rounded = np.where(z_relaxed >= 0.5 * z_min, np.maximum(z_relaxed, z_min), 0.0)  # the filter after the fact
    assert active.merit < float(merit(model.evaluate(rounded, with_gradient=False).nominal))


def test_no_single_switch_improves_the_result():
    from fes_gym.synthesis.pulses import switch_gains

    leg, model, ref, solve = _small_problem()
    z_relaxed, _, _ = solve(OnOff.everything(model.n_vars), np.full(model.n_vars, 0.1))
    residuals = lambda traj: S.tracking_residuals(traj, ref, S.WEIGHTINGS[1])  # noqa: E731
    active = deliverable(model, z_relaxed, solve, residuals)
    m, kept, refitted = switch_gains(model, active.z, threshold_z(model), residuals)
    assert m == pytest.approx(active.merit) and kept.max() <= 1e-6 * m


def test_write_pattern_refuses_a_sub_threshold_pulse(tmp_path):
    leg = load_subject("S6L")
    r = S.SynthesisResult("strategy1", "S6L", True, "", np.array([0.0, 30.0, 100.0]), np.zeros(3), 0.25, 1, 1,
                          0.0, 0.0)
    with pytest.raises(S.SynthesisFailed, match="PW 30 us is below the leg's threshold"):
        S.write_pattern(tmp_path / "p.csv", r, leg)
    assert not list(tmp_path.iterdir())


def test_synthesize_command_writes_only_deliverable_pulses(tmp_path, capsys):
    out = tmp_path / "s1.csv"
    assert synthesize_main(["--strategy", "1", "--subject", "S6L", "--out", str(out)]) == 0
    proto = read_protocol(out)
    pw = np.concatenate([proto.pw_q_us, proto.pw_h_us])
    assert pw.max() <= 420.0 and not np.any((pw > 0) & (pw < 55.417)) and pw.max() > 200.0
