"""Optimal stimulation synthesis: the rollouts behind the gradients, the paper's findings on our
model (Sects. 3.1-3.2), safety of every pattern (including failed solves), Table 2 and the MPC."""

from types import SimpleNamespace

import numpy as np
import pytest

from fes_gym import criteria
from fes_gym.io import read_protocol
from fes_gym.model.muscles import with_muscle_model
from fes_gym.simulator import simulate
from fes_gym.subjects import SUBJECTS, load_subject
from fes_gym.synthesis import strategies as S
from fes_gym.synthesis.mpc import MPCController, run_closed_loop
from fes_gym.synthesis.problem import PatternModel, protocol_from_samples
from lab.synthesis.table2 import fit_fcm, identification_profile, table2_row

PW_MAX = 420.0


def _in_pw_range(*pws):
    return all(np.all(np.isfinite(pw)) and np.min(pw) >= 0.0 and np.max(pw) <= PW_MAX for pw in pws)


def _deliverable(pw_min_us, *pws):
    """Every pulse either not delivered (0) or at the leg's threshold PW_min or above."""
    return all(not np.any((np.asarray(pw) > 0.0) & (np.asarray(pw) < pw_min_us)) for pw in pws)


@pytest.fixture(scope="module")
def leg():
    return load_subject("S6L")


@pytest.fixture(scope="module")
def complete(leg):
    """The complete-system runs of Sect. 3.1 on S6L, replayed with the project's simulator."""
    runs = {"s1": S.strategy1(leg, weighting=1), "s1w2": S.strategy1(leg, weighting=2),
            "s2": S.strategy2(leg), "s3": S.strategy3(leg)}
    return {k: (r, S.pattern_criteria(S.replay(leg, r), r.reference_deg)) for k, r in runs.items()}


def test_rollouts_are_the_simulator(leg, rng):
    model = PatternModel(leg, 20, 0.25)
    z = rng.uniform(0, 1, model.n_vars)
    ev = model.evaluate(z)
    pw_q, pw_h = model.samples_us(z)
    t, q, h = protocol_from_samples(pw_q, pw_h, 0.25)
    sim = simulate(leg, t, q, h)
    assert np.max(np.abs(ev.nominal.theta_deg - sim.theta_deg)) < 1e-9
    for b in (0, 7, 19, 20, 33, 39):  # restarted from a checkpoint == simulated from rest with z + dz
        z2 = z.copy()
        z2[b] += ev.dz[b]
        full = model.evaluate(z2, with_gradient=False).nominal.theta_deg
        assert np.max(np.abs(ev.perturbed.theta_deg[b] - full)) < 1e-9


def test_forward_step_turns_back_at_pw_max(leg):
    model = PatternModel(leg, 4, 0.25)
    ev = model.evaluate(np.array([1.0, 0.5, 0.0, 0.995, 1.0, 0.2, 0.3, 0.4]))
    assert ev.dz[0] < 0 and ev.dz[3] < 0 and ev.dz[1] > 0 and ev.dz[2] > 0


@pytest.mark.slow
def test_strategy1_tracks_the_quintic(complete):
    r, crit = complete["s1"]
    assert r.success and crit["nrmsd_pct"] <= 2.0


@pytest.mark.slow
def test_strategy3_reaches_the_final_state_within_eq14(complete):
    r, crit = complete["s3"]
    assert r.success
    assert abs(crit["final_theta_deg"] - 30.0) <= 1.0 and abs(crit["final_dtheta_deg_s"]) <= 5.0


@pytest.mark.slow
def test_strategy3_honours_every_path_constraint_of_eq14(leg, complete):
    r, _ = complete["s3"]
    lim = S.Strategy3Limits()
    sim = S.replay(leg, r)
    rows = slice(None, None, lim.every_rows)  # where Eq. 14 is imposed; between them within 0.1 deg/s
    for every, tol in ((rows, lim.path_tol), (slice(None), 0.1)):
        th, om = sim.theta_deg[every], sim.dtheta_deg_s[every]
        assert lim.theta_min_deg - tol <= th.min() and th.max() <= lim.theta_max_deg + tol
        assert np.abs(om).max() <= lim.dtheta_max_deg_s + tol
        assert om.max() <= lim.direction_slack_deg_s + tol  # one direction: extension only
    assert abs(sim.theta_deg[-1] - 30.0) <= lim.final_angle_tol_deg
    assert abs(sim.dtheta_deg_s[-1]) <= lim.final_velocity_tol_deg_s


@pytest.mark.slow
def test_strategy3_has_clearly_lower_muscular_effort(complete):
    e_mus = {k: complete[k][1]["e_mus"] for k in ("s1", "s2", "s3")}
    assert e_mus["s3"] < 0.9 * min(e_mus["s1"], e_mus["s2"])


@pytest.mark.slow
def test_joint_energy_is_much_closer_than_muscular_energy(complete):
    def spread(key):
        v = [complete[k][1][key] for k in ("s1", "s2", "s3")]
        return (max(v) - min(v)) / max(v)
    assert spread("e_art_w") < 0.5 * spread("e_mus")


@pytest.mark.slow
def test_strategy3_has_lower_cocontraction(complete):
    """The seed's finding, on patterns whose pulses are all 0 or >= PW_min: lower by Eq. 17's time
    average and by Eq. 17 weighted with Tq + Th."""
    for key in ("mean_r_co", "torque_weighted_r_co"):
        r_co = {k: complete[k][1][key] for k in ("s1", "s2", "s3")}
        assert r_co["s3"] < min(r_co["s1"], r_co["s2"]), key


@pytest.mark.slow
def test_weighting2_lowers_cocontraction_and_raises_tracking_error(complete):
    w1, w2 = complete["s1"][1], complete["s1w2"][1]
    assert w2["mean_r_co"] < w1["mean_r_co"]
    assert w2["nrmsd_pct"] > w1["nrmsd_pct"]


@pytest.mark.slow
def test_strategy2_reference_keeps_the_boundary_conditions_and_lowers_eq12(leg, complete):
    r, _ = complete["s2"]
    t = np.arange(501) * 0.01
    ref = r.reference_deg
    assert ref[0] == pytest.approx(90.0) and ref[-1] == pytest.approx(30.0)
    assert abs(np.gradient(ref, t)[0]) < 0.1 and abs(np.gradient(ref, t)[-1]) < 0.1
    quintic = criteria.quintic_reference(t)
    assert S.joint_power_cost(leg, t, ref) <= S.joint_power_cost(leg, t, quintic)


@pytest.mark.slow
def test_every_pattern_and_written_file_is_within_pw_max(complete, leg, tmp_path):
    for key, (r, _) in complete.items():
        assert r.success, key
        assert _in_pw_range(r.pw_q_us, r.pw_h_us, *r.protocol()[1:])
        S.write_pattern(tmp_path / f"{key}.csv", r, leg)
        proto = read_protocol(tmp_path / f"{key}.csv")
        assert _in_pw_range(proto.pw_q_us, proto.pw_h_us)


@pytest.mark.slow
def test_no_fresh_pattern_has_a_sub_threshold_pulse(complete, leg, tmp_path):
    """Strategies 1-3 and both weightings, as solved and as written: each PW 0 or >= PW_min (~55 us);
    and each still drives the quadriceps well above the threshold."""
    assert leg.pw_min_us == pytest.approx(55.417, abs=1e-3)
    for key, (r, _) in complete.items():
        S.write_pattern(tmp_path / f"{key}.csv", r, leg)
        proto = read_protocol(tmp_path / f"{key}.csv")
        assert _deliverable(leg.pw_min_us, r.pw_q_us, r.pw_h_us, proto.pw_q_us, proto.pw_h_us), key
        assert r.pw_q_us.max() > 100.0, key


def _broken_solver(x_value):
    def solver(fun, z0, **kwargs):
        return SimpleNamespace(x=np.full_like(np.asarray(z0, float), x_value), status=0, success=False,
                               message="forced failure", njev=1, nfev=1, cost=np.nan, fun=np.nan, nit=1)
    return solver


PRODUCERS = {  # every pattern producer, each as short as it can be made
    "strategy1": lambda leg: S.strategy1(leg),
    "strategy1_w2": lambda leg: S.strategy1(leg, weighting=2),
    "strategy2": lambda leg: S.strategy2(leg),
    "strategy3": lambda leg: S.strategy3(leg, sqp_maxiter=1),
    "reduced": lambda leg: S.reduced(leg, sample_s=2.0),
}


@pytest.mark.parametrize("x_value", [np.nan, 7.0, -3.0])
@pytest.mark.slow
def test_a_failed_solve_is_reported_and_never_written(leg, tmp_path, monkeypatch, x_value):
    """Every producer, its optimiser forced to fail (returning NaN, or PW far outside [0, PW_max]):
    reported as failed, PW still in [0, PW_max], and write_pattern refuses it (no file, not even a partial one)."""
    monkeypatch.setattr(S, "_least_squares", _broken_solver(x_value))
    monkeypatch.setattr(S, "_minimize", lambda method, fun, z0, **kw: _broken_solver(x_value)(fun, z0))
    for name, produce in PRODUCERS.items():
        r = produce(leg)
        assert not r.success, name
        assert _in_pw_range(r.pw_q_us, r.pw_h_us, *r.protocol()[1:]), name
        out = tmp_path / f"{name}.csv"
        with pytest.raises(S.SynthesisFailed):
            S.write_pattern(out, r, leg)
        assert not list(tmp_path.iterdir())


def test_an_iteration_limit_is_a_failure_not_a_result(leg, tmp_path):
    r = S.strategy1(leg, max_batches=1)
    assert not r.success and _in_pw_range(r.pw_q_us, r.pw_h_us)
    with pytest.raises(S.SynthesisFailed):
        S.write_pattern(tmp_path / "p.csv", r, leg)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("muscle_model", ["huxley", "ding"])
@pytest.mark.parametrize("x_value", [None, np.nan, 7.0, -3.0])  # None: scipy's own solver
def test_mpc_actions_stay_within_pw_max_when_its_solver_fails(leg, monkeypatch, x_value, muscle_model):
    from fes_gym.synthesis import mpc

    leg = with_muscle_model(leg, muscle_model)  # Huxley: the leg itself
    ref = lambda t: criteria.repetitive_reference(t, 40.0, cycles=1)  # noqa: E731
    if x_value is not None:
        monkeypatch.setattr(mpc, "least_squares", _broken_solver(x_value))
    ctrl = MPCController(leg, ref, muscles=(0, 1))
    run = run_closed_loop(leg, ctrl.act, ref, 2.0, fatigue=True)
    assert _in_pw_range(run.pw_q_us, run.pw_h_us) and _deliverable(leg.pw_min_us, run.pw_q_us, run.pw_h_us)
    for theta, dtheta in ((900.0, 1800.0), (-900.0, -1800.0), (np.nan, 0.0)):  # absurd measurements
        pw = ctrl.act(2.05, theta, dtheta)
        assert _in_pw_range(pw) and _deliverable(leg.pw_min_us, pw)


@pytest.mark.slow
def test_written_pattern_replays_to_the_reported_criteria(leg, complete, tmp_path):
    r, crit = complete["s1"]
    path = tmp_path / "p.csv"
    S.write_pattern(path, r, leg)
    proto = read_protocol(path)
    assert proto.metadata["subject"] == "S6L" and proto.pw_q_us.max() <= PW_MAX
    sim = simulate(leg, proto.t_s, proto.pw_q_us, proto.pw_h_us)
    assert criteria.nrmsd(sim.theta_deg, r.reference_deg) == pytest.approx(crit["nrmsd_pct"], rel=1e-3, abs=1e-3)


def test_fcm_fit_recovers_the_validation_day_leg():
    t, pw = identification_profile()
    day = load_subject("S9R", "updated")
    measured = simulate(day, t, pw).theta_deg
    assert fit_fcm(load_subject("S9R", "first"), t, pw, measured) == pytest.approx(400.0, rel=1e-3)


@pytest.mark.slow
def test_table2_updated_model_is_no_worse_and_equal_for_s6l():
    # coarse samples (1 s) keep the test short; the results use 0.25 s
    rows = {n: table2_row(n, sample_s=1.0)[0] for n in SUBJECTS}
    for row in rows.values():
        assert row.success
        assert row.nrmsd_updated_pct <= row.nrmsd_first_pct + 1e-9
    s6l = rows["S6L"]
    assert not s6l.model_changed and s6l.nrmsd_updated_pct == s6l.nrmsd_first_pct
    assert rows["S9R"].nrmsd_updated_pct < 0.5 * rows["S9R"].nrmsd_first_pct


@pytest.mark.slow
def test_reduced_system_is_quadriceps_only_on_the_repetitive_reference():
    leg = load_subject("S9R")
    r = S.reduced(leg, sample_s=1.0)
    assert r.success and not r.pw_h_us.any() and r.duration_s == 24.0
    assert _deliverable(leg.pw_min_us, r.pw_q_us)
    assert np.ptp(r.reference_deg) == pytest.approx(25.0)  # SPEC 4: A = 25 deg for S9R
    assert r.pw_q_us.min() >= 0 and r.pw_q_us.max() <= PW_MAX


@pytest.mark.parametrize("subject", ["S7L", "S9R"])  # validation-day quadriceps 0.37x and 3.2x the model's
@pytest.mark.slow
def test_mpc_reestimates_fcm_and_keeps_tracking_on_a_changed_leg(subject):
    # planned on the first-identified leg, run on the validation-day leg with fatigue on. Amplitude 25 deg:
    # S7L's validation-day quadriceps (100 N) holds at most ~58 deg at PW_max, so SPEC 4's 40 deg (50 deg)
    # is out of reach for any controller (mpc.md); at 25 deg both legs can follow the reference.
    model, plant = load_subject(subject, "first"), load_subject(subject, "updated")
    ref = lambda t: criteria.repetitive_reference(t, 25.0, cycles=1)  # noqa: E731
    runs = {}
    for estimate in (True, False):
        ctrl = MPCController(model, ref, estimate_fcm=estimate)
        runs[estimate] = (run_closed_loop(plant, ctrl.act, ref, 8.0, fatigue=True), ctrl)
    (adaptive, ctrl), (fixed, _) = runs[True], runs[False]
    truth = plant.fcm_updated_n / model.fcm_first_n * adaptive.mu_q[-1]  # Fcm factor incl. fatigue
    assert ctrl.fcm_scale == pytest.approx(truth, rel=0.05)
    assert adaptive.nrmsd_pct < 3.0 and adaptive.nrmsd_pct < 0.2 * fixed.nrmsd_pct
    for run in (adaptive, fixed):
        assert run.pw_q_us.min() >= 0 and run.pw_q_us.max() <= PW_MAX and not run.pw_h_us.any()
        assert _deliverable(model.pw_min_us, run.pw_q_us)
    ctrl.reset()
    assert ctrl.fcm_scale == 1.0 and not ctrl.replan_ms


@pytest.mark.slow
def test_mpc_leaves_a_plan_at_zero_when_the_reference_moves():
    """A warm start at PW 0 (after a rest) must not stay there: the first delivered pulse's jump in
    recruitment (alpha(0+) > 0) made the forward difference say 'stay at 0' (found in evaluate.py, S7L)."""
    leg = load_subject("S7L")
    ref = lambda t: criteria.repetitive_reference(t, 40.0, cycles=1)  # noqa: E731
    ctrl = MPCController(leg, ref)
    ctrl.z[:] = 0.0  # what a long rest leaves
    run = run_closed_loop(leg, ctrl.act, ref, 8.0, fatigue=True)
    assert run.nrmsd_pct < 3.0 and run.pw_q_us.max() > 100.0


def test_committed_patterns_are_within_pw_max_and_replay_as_reported():
    """results/synthesis/patterns/: every file within [0, PW_max] with no pulse in (0, PW_min), and each
    replays to the NRMSD that synthesis.json reports for it."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "results" / "synthesis"
    paths = sorted((root / "patterns").glob("*.csv"))
    if not paths:
        pytest.skip("no committed patterns")
    names = {p.stem for p in paths}
    assert {"strategy1_S6L", "strategy1_w2_S6L", "strategy2_S6L", "strategy3_S6L"} <= names
    assert {f"reduced_{n}" for n in SUBJECTS} <= names
    report = json.loads((root / "synthesis.json").read_text())
    for path in paths:
        proto = read_protocol(path)
        assert _in_pw_range(proto.pw_q_us, proto.pw_h_us), path.name
        pw_min_us = load_subject(proto.metadata["subject"]).pw_min_us
        assert _deliverable(pw_min_us, proto.pw_q_us, proto.pw_h_us), path.name
        if path.stem.startswith("reduced_"):
            leg = load_subject(proto.metadata["subject"])
            sim = simulate(leg, proto.t_s, proto.pw_q_us, proto.pw_h_us)
            ref = criteria.repetitive_reference(proto.t_s, criteria.repetitive_amplitude_deg(leg.name))
            expected = report["reduced"][leg.name]["nrmsd_pct"]
            assert criteria.nrmsd(sim.theta_deg, ref) == pytest.approx(expected, rel=1e-3, abs=1e-3), path.name


def test_solvers_leave_threads_to_the_caller_who_scopes_them(leg, monkeypatch):
    """A solve changes no thread setting; ``single_threaded`` sets numba and BLAS to one thread for its
    block (nested blocks too) and puts the previous counts back."""
    import numba

    from fes_gym.synthesis import runtime

    before, numba_before = runtime.blas_threads(), numba.get_num_threads()
    seen = []

    def spy(fun, z0, **kwargs):
        seen.append((runtime.blas_threads(), numba.get_num_threads()))
        return _broken_solver(np.nan)(fun, z0)

    monkeypatch.setattr(S, "least_squares", spy)
    S.strategy1(leg)
    assert seen[0] == (before, numba_before)
    with runtime.single_threaded():
        with runtime.single_threaded():
            S.strategy1(leg)
        assert (runtime.blas_threads(), numba.get_num_threads()) == ([1] * len(before), 1)
    assert all(n == 1 for n in seen[-1][0]) and seen[-1][1] == 1
    assert (runtime.blas_threads(), numba.get_num_threads()) == (before, numba_before)


def test_synthesis_report_judges_the_data_and_writes_what_it_judged():
    """The findings are decided from the numbers (not inside sentences): the committed study's numbers give
    its committed verdicts (strategy 3 co-contracts least), and a study where it does not gives the
    opposite verdict and adds the paragraph on the disagreement."""
    import copy
    import json
    from pathlib import Path

    from lab.synthesis import report, study
    from lab.synthesis.table2 import Table2Row

    res = json.loads((Path(__file__).parents[1] / "results" / "synthesis" / "synthesis.json").read_text())
    rows = [Table2Row(**r) for r in res["table2"]]
    found = study.complete_system_findings(res["complete_system_S6L"]) + study.table2_findings(rows)
    assert [(f.name, f.holds) for f in found] == [(f["name"], f["holds"]) for f in res["findings"]]
    text = report.synthesis_markdown(res, found, "cmd")
    assert f"- {study.LOWER_R_CO} (mean R_co below both): holds" in text and "- Co-contraction:" not in text
    flipped = copy.deepcopy(res)
    flipped["complete_system_S6L"]["strategy3"]["mean_r_co"] = 0.5
    found = study.complete_system_findings(flipped["complete_system_S6L"]) + study.table2_findings(rows)
    text = report.synthesis_markdown(flipped, found, "cmd")
    assert f"- {study.LOWER_R_CO} (mean R_co below both): **does not hold** (mean R_co strategy 3 0.5000;" in text
    assert "- Co-contraction:" in text
