"""Diagnosis: kernel variant, noise floor, windows, naming on 30 s recordings, CLI contract."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from fes_gym import load_subject
from fes_gym.diagnose import core
from fes_gym.diagnose.__main__ import main
from fes_gym.diagnose.effects.fatigue import NO_RECOVERY_PER_S
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case, write_case
from fes_gym.diagnose.models import delayed, schedule, simulate_effects
from fes_gym.diagnose.signals import (
    NoiseFloor,
    causal_lag_s,
    noise_floor,
    sensor_filter,
    windows,
)
from fes_gym.grid import MAX_SUBSTEP_S
from fes_gym.model import FatigueParams
from fes_gym.simulator import simulate


def _rc(argv):
    """main's exit status, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


SPEC6_KEYS = {"subject", "effect", "explanation", "windows", "parameters", "fit", "candidates", "effects",
              "unexplained"}
FIT_KEYS = {"nominal_nrmsd_pct", "corrected_nrmsd_pct", "heldout_nominal_nrmsd_pct", "heldout_corrected_nrmsd_pct"}


def _bursts(duration_s=30.0):
    t = np.arange(int(duration_s * FS_HZ) + 1) / FS_HZ
    level = 220.0 + 180.0 * np.abs(np.sin(0.37 * t))
    return t, np.where(np.mod(t, 5.0) < 2.5, np.round(level), 0.0)


def test_kernel_matches_simulator_nominal_and_fatigue():
    leg = load_subject("S6L")
    t, pw = _bursts(10.0)
    sched = schedule(leg, t, pw, np.zeros_like(t), max_step_s=MAX_SUBSTEP_S)  # the simulator's grid
    spec_fatigue = {"loss_rate_per_s": 0.7 / 20.0, "curvature": 1 / 0.7, "recovery_per_s": 1 / 50.0}
    theta, mu = simulate_effects(leg, sched, [{}, {"fatigue": spec_fatigue}])
    ref = simulate(leg, t, pw)
    ref_f = simulate(leg, t, pw, fatigue=FatigueParams(0.3, 20.0, 50.0))
    assert np.max(np.abs(theta[0] - ref.theta_deg)) < 1e-3  # same equations; the simulator may use fastmath
    assert np.max(np.abs(theta[1] - ref_f.theta_deg)) < 1e-3
    assert mu[1, -1] == pytest.approx(ref_f.mu_q[-1], abs=1e-6) and mu[1, -1] < 0.95


def test_pulse_delay_is_a_time_shift_of_the_response():
    leg = load_subject("S7L")
    t, pw = _bursts(8.0)
    sched = schedule(leg, t, pw, np.zeros_like(t), max_step_s=2.5e-3)
    theta, _ = simulate_effects(leg, sched, [{}, {}], delay_steps=np.array([0, 20]))  # 20 x 2.5 ms
    assert np.max(np.abs(theta[1] - delayed(t, theta[0], 0.050))) < 1e-9
    assert np.max(np.abs(theta[1] - theta[0])) > 1.0


@pytest.mark.parametrize("filtered", [True, False])
def test_noise_floor_recovers_sensor_noise(filtered):
    rng = np.random.default_rng(3)
    e = rng.normal(0.0, 0.4, 3001)
    if filtered:
        b, a = signal.butter(4, 30.0 / 50.0)
        e = signal.filtfilt(b, a, e)
    slow = 2.0 * np.sin(2 * np.pi * 0.2 * np.arange(3001) / FS_HZ)  # model error lives below 3 Hz
    nf = noise_floor(e + slow, FS_HZ)
    assert nf.rms_deg == pytest.approx(e.std(), rel=0.08)


def test_windows_cover_a_bump_and_nothing_else():
    t = np.arange(3001) / FS_HZ
    rng = np.random.default_rng(1)
    r = rng.normal(0, 0.3, t.size) + np.where((t > 10) & (t < 12), 2.0, 0.0)
    nf = noise_floor(r, FS_HZ)
    w = windows(t, r, nf)
    assert len(w) == 1 and 9.7 < w[0][0] < 10.2 and 11.8 < w[0][1] < 12.3
    assert windows(t, rng.normal(0, 0.3, t.size), NoiseFloor(0.3, 0.3, 0.3**2 / 50, FS_HZ)) == []


@pytest.fixture(scope="module")
def diagnosed():
    """30 s recordings of S6L with one concealed effect each (or none), diagnosed once."""
    leg = load_subject("S6L")
    out = {}
    for k, (effect, form) in enumerate([(None, None), ("force_capacity_shift", "fcm_and_kcm"),
                                        ("fatigue", "no_recovery"), ("electromechanical_delay", "pulse_grid")]):
        rng = np.random.default_rng(40 + k)
        effects = [draw_effect(rng, effect, form)] if effect else []
        case = make_case(rng, leg, effects, 30.0, noise_deg=0.3)
        out[effect or "none"] = (case, core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg))
    return out


@pytest.mark.slow
def test_none_is_answered_none(diagnosed):
    _, d = diagnosed["none"]
    assert d.effect == "none" and not d.unexplained and d.windows == []
    assert d.fit["heldout_corrected_nrmsd_pct"] < 1.5 * d.fit["heldout_noise_floor_nrmsd_pct"]


@pytest.mark.parametrize("effect", ["force_capacity_shift", "fatigue", "electromechanical_delay"])
def test_effect_is_named_sized_and_fit_improves(diagnosed, effect):
    case, d = diagnosed[effect]
    truth = case.truth["effects"][0]
    assert d.effect == effect
    f = d.fit
    assert f["heldout_corrected_nrmsd_pct"] < 0.5 * f["heldout_nominal_nrmsd_pct"]
    assert f["heldout_corrected_nrmsd_pct"] < 1.5 * f["heldout_noise_floor_nrmsd_pct"]
    p = d.parameters
    if effect == "force_capacity_shift":
        assert p["fcm_factor"] == pytest.approx(truth["fcm_factor"], rel=0.05)
    elif effect == "fatigue":
        assert 100.0 - p["capacity_end_pct"] == pytest.approx(truth["size"], rel=0.2)
    else:
        assert p["delay_ms"] == pytest.approx(truth["delay_ms"], rel=0.1)
    gap = np.abs(case.clean_deg - case.nominal_deg) > 1.0
    inside = np.zeros(gap.size, bool)
    for a, b in d.windows:
        inside |= (case.t_s >= a) & (case.t_s <= b)
    assert inside[gap].mean() > 0.9


@pytest.mark.slow
def test_cli_writes_spec6_outputs(tmp_path, capsys):
    rng = np.random.default_rng(9)
    leg = load_subject("S10R")
    case = make_case(rng, leg, [draw_effect(rng, "recruitment_shift", "threshold")], 30.0, noise_deg=0.25)
    csv = tmp_path / "rec.csv"
    write_case(case, csv, tmp_path / "hidden" / "truth.json")
    assert "threshold" not in csv.read_text()  # the recording carries no hint of the truth
    out = tmp_path / "out"
    assert main([str(csv), "--subject", "S10R", "--out", str(out)]) == 0
    dj = json.loads((out / "diagnosis.json").read_text())
    assert SPEC6_KEYS <= set(dj) and FIT_KEYS <= set(dj["fit"])
    assert dj["effect"] == "recruitment_shift" == dj["effects"][0]["effect"]
    truth = case.truth["effects"][0]
    assert dj["parameters"]["threshold_shift_us"] == pytest.approx(truth["threshold_shift_us"], rel=0.1)
    assert (out / "diagnosis.md").stat().st_size > 500 and (out / "diagnosis.png").stat().st_size > 10000
    assert "recruitment" in capsys.readouterr().out


@pytest.mark.slow
def test_cli_takes_a_recordings_pw_above_the_safety_limit_as_recorded(tmp_path, capsys):
    """Another stimulator's 500 us pulses (SPEC §1): diagnosed, and the answer says they were taken as recorded."""
    rng = np.random.default_rng(4)
    leg = load_subject("S6L")
    t = np.round(np.arange(0.0, 20.0 + 1e-9, 0.01), 10)
    pw_q = np.where((t % 4.0) < 2.0, 500.0, 0.0)
    theta = simulate(leg, t, pw_q, recorded_pw=True).theta_deg + rng.normal(0.0, 0.2, t.size)
    csv = tmp_path / "rec.csv"
    csv.write_text("time_s,pw_quadriceps_us,knee_angle_deg\n"
                   + "".join(f"{a:.2f},{p:g},{b:.4f}\n" for a, p, b in zip(t, pw_q, theta)))
    out = tmp_path / "out"
    assert main([str(csv), "--subject", "S6L", "--out", str(out)]) == 0
    dj = json.loads((out / "diagnosis.json").read_text())
    assert dj["model"]["pw_taken_as_recorded_up_to_us"] == 500.0 and dj["effect"] == "none"
    assert "taken as recorded" in dj["explanation"] and "taken as recorded" in capsys.readouterr().err


_GOOD = ("time_s,pw_quadriceps_us,knee_angle_deg\n"
         + "".join(f"{k / 100:.2f},{300 if k % 200 < 100 else 0},90\n" for k in range(500)))


@pytest.mark.parametrize("content, needle, extra", [
    ("time_s,pw_quadriceps_us,knee_angle_deg\n0,0,90\n0.01,abc,90\n", ":3:2", []),
    ("time_s,pw_quadriceps_us\n0,0\n0.01,100\n", "knee_angle_deg", []),
    ("time_s,pw_quadriceps_us,knee_angle_deg\n0,0,90\n0.01,1001,90\n", "exceeds", []),
    ("0,0,90\n0.01,100,90\n", "no header", []),
    ("", "no header", []),
    ("time_s,pw_quadriceps_us,knee_angle_deg\n0,0,90\n0.01,100,nan\n0.02,0,90\n", "finite", []),
    ("time_s,pw_quadriceps_us,knee_angle_deg\n0,0,90\n0.02,100,90\n0.01,0,90\n", "increase", []),
    ("time_s,pw_quadriceps_us,knee_angle_deg\n0,0,90\n0.01,100,90\n0.03,0,90\n", "uniform", []),
    (None, "no such file", []),
    (_GOOD, "S99X", ["--subject", "S99X"]),
    (_GOOD, "--fcm", ["--fcm", "strong"]),
])
def test_cli_bad_recording_exits_2_with_one_line(tmp_path, capsys, content, needle, extra):
    csv = tmp_path / "bad.csv"
    if content is not None:
        csv.write_text(content)
    out = tmp_path / "out"
    assert _rc([str(csv), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_diagnosis_never_imports_the_generator():
    src = Path(core.__file__).parent
    for path in [*src.glob("*.py"), *src.glob("effects/*.py")]:
        if path.stem in ("generator", "benchmark", "long_benchmark", "bench", "seed_case"):
            continue  # the proof's side: these make and judge the recordings
        name = path.name
        tree = ast.parse(path.read_text())
        imported = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        assert not any("generator" in m or "benchmark" in m for m in imported), name


@pytest.mark.parametrize("decimals", [4, 2])
@pytest.mark.parametrize("kind", ["zero_phase", "causal", "none", "zero_phase_2x2"])
def test_sensor_filter_is_read_from_the_noise_spectrum(kind, decimals):
    rng = np.random.default_rng(11)
    b, a = signal.butter(4, 30.0 / 50.0)
    b2, a2 = signal.butter(2, 30.0 / 50.0)
    e = rng.normal(0.0, 0.3, 3001)
    x = {"zero_phase": lambda v: signal.filtfilt(b, a, v), "causal": lambda v: signal.lfilter(b, a, v),
         "none": lambda v: v, "zero_phase_2x2": lambda v: signal.filtfilt(b2, a2, v)}[kind](e)
    slow = 20.0 * np.sin(2 * np.pi * 0.1 * np.arange(3001) / FS_HZ)  # model error lives below 3 Hz
    assert sensor_filter(np.round(x + slow, decimals) - slow, FS_HZ)[0] == kind  # CSV rounding does not fool it
    assert causal_lag_s(FS_HZ) == pytest.approx(9.5e-3, abs=0.1e-3)  # 4th-order 30 Hz Butterworth at 100 Hz


@pytest.mark.parametrize("effect", [None, "electromechanical_delay"])
@pytest.mark.slow
def test_causally_filtered_recording_lag_is_the_sensors(effect):
    """A causal anti-noise filter delays the angle by ~9.5 ms: not an electromechanical delay, and a
    real one is sized without it."""
    leg = load_subject("S9L")
    rng = np.random.default_rng(77)
    eff = [{"effect": effect, "form": "pulse_grid", "delay_ms": 40.0}] if effect else []
    case = make_case(rng, leg, eff, 30.0, noise_deg=0.3, filter_kind="causal")
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    assert d.fit["measurement_filter"] == "causal" and d.fit["measurement_filter_lag_ms"] == pytest.approx(9.5, abs=0.1)
    assert d.effect == (effect or "none") and not d.unexplained
    if effect:
        assert d.parameters["delay_ms"] == pytest.approx(40.0, abs=2.0)
    else:
        assert d.windows == []


@pytest.mark.slow
def test_one_pw_level_cannot_separate_capacity_from_recruitment():
    """At a single PW a capacity factor and a recruitment shift change the force alike: say so."""
    leg = load_subject("S6L")
    rng = np.random.default_rng(5)
    t = np.arange(3001) / FS_HZ
    pw = np.where(np.mod(t, 5.0) < 2.0, 300.0, 0.0)
    case = make_case(rng, leg, [{"effect": "force_capacity_shift", "form": "fcm_and_kcm", "fcm_factor": 0.7}], 30.0,
                     noise_deg=0.3, pw_q_us=pw)
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    assert d.effect == "force_capacity_shift" and d.ambiguous_with == ["recruitment_shift"]  # the seed's finding first
    assert d.parameters["fcm_factor"] == pytest.approx(0.7, rel=0.03)
    assert "cannot tell it apart" in d.explanation


def _ratio(d):
    """Held-out corrected NRMSD over the noise floor's."""
    return d.fit["heldout_corrected_nrmsd_pct"] / d.fit["heldout_noise_floor_nrmsd_pct"]


@pytest.mark.slow
def test_recruitment_change_with_a_slope_change_is_fitted_to_the_noise():
    """A recruitment change that also flattens the curve: threshold and slope both recovered."""
    leg = load_subject("S10R")
    rng = np.random.default_rng(21)
    eff = {"effect": "recruitment_shift", "form": "threshold_and_slope", "threshold_shift_us": -40.0,
           "slope_factor": 0.7}
    case = make_case(rng, leg, [eff], 30.0, noise_deg=0.25)
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    assert d.effect == "recruitment_shift" and not d.unexplained
    assert d.parameters["threshold_shift_us"] == pytest.approx(-40.0, abs=2.0)
    assert d.parameters["slope_factor"] == pytest.approx(0.7, rel=0.03)
    assert d.parameters["c2"] == pytest.approx(0.7 * leg.quadriceps.c2, rel=0.03)
    assert _ratio(d) < 1.5 and "slope x0.70 (flatter)" in d.explanation


@pytest.mark.parametrize("form, seed, floor_above_0", [("no_recovery", 32, True), ("linear", 51, False)])
@pytest.mark.slow
def test_quadriceps_only_fatigue_with_hamstrings_stimulated_is_fitted_to_the_noise(form, seed, floor_above_0):
    """The generator's non-SPEC fatigue forms spare the hamstrings and do not recover: with hamstring
    bursts in the rests the candidate's switch says so, its recovery rate goes to 0, and the fit
    reaches the noise floor (the linear loss with a curvature below 1: no floor reached)."""
    leg = load_subject("S9L")
    rng = np.random.default_rng(seed)
    eff = ({"effect": "fatigue", "form": form, "tau_activation_s": 15.0, "mu_min": 0.4} if form == "no_recovery"
           else {"effect": "fatigue", "form": form, "loss_per_activation_s": 0.03})
    case = make_case(rng, leg, [eff], 30.0, noise_deg=0.25, hamstrings=True)
    assert case.pw_h_us.max() > 0
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    p = d.parameters
    assert d.effect == "fatigue" and not d.unexplained and _ratio(d) < 1.5
    assert p["hamstrings"] == 0.0 and p["recovery_per_s"] < NO_RECOVERY_PER_S and "t_rec_s" not in p
    assert 100.0 - p["capacity_end_pct"] == pytest.approx(100.0 - 100.0 * case.truth["capacity_end"], rel=0.1)
    assert (p["curvature"] > 1.0) == floor_above_0 and ("mu_min" in p) == floor_above_0
    assert "hamstrings do not fatigue" in d.explanation and "no recovery" in d.explanation


def test_switch_is_tried_and_charged_only_with_hamstring_stimulation(diagnosed):
    """Without hamstring stimulation the fatigue fit keeps SPEC's form (no switch, no extra parameter)."""
    case, d = diagnosed["fatigue"]
    assert not case.pw_h_us.any() and "hamstrings" not in d.parameters


@pytest.mark.slow
def test_structure_left_by_more_effects_than_the_diagnosis_combines_is_flagged_and_described():
    """Three effects at once (the diagnosis combines at most two): flagged unexplained, remainder described; what it
    names is among the three (which of them depends on which fits stay inside their ranges)."""
    leg = load_subject("S7L")
    rng = np.random.default_rng(41)
    effs = [{"effect": "force_capacity_shift", "form": "fcm_and_kcm", "fcm_factor": 0.6},
            {"effect": "electromechanical_delay", "form": "pulse_grid", "delay_ms": 60.0},
            {"effect": "passive_stiffness", "form": "cubic", "torque_at_60deg_nm": 4.0, "width_rad": 0.5}]
    case = make_case(rng, leg, effs, 30.0, noise_deg=0.25)
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    assert d.effect in {e["effect"] for e in effs} and d.unexplained and _ratio(d) > 1.5
    assert "What remains is" in d.explanation and "x the noise floor" in d.explanation
    assert d.residual_windows  # where the corrected model still misses


@pytest.mark.slow
def test_pair_whose_first_effect_alone_extrapolates_worse_than_none_is_found(tmp_path):
    """Benchmark case 9036 (S9R, 90 s): Fcm x1.40 and a no-recovery fatigue to 62 %. The shift alone fits
    the fitted part best of all singles but predicts the fatigued held-out part worse than `none`, so it is
    not among the two best singles by score; it still anchors the pairs, and the pair is found."""
    from lab.diagnose.benchmark import plan, run_case

    spec = plan(seed_base=9000)[36]
    assert spec["effects"] == [("force_capacity_shift", None), ("fatigue", None)] and spec["leg"] == "S9R"
    row = run_case(spec, tmp_path)
    assert row["forms"] == ["fcm_and_kcm", "no_recovery"]
    assert sorted(row["found"]) == ["fatigue", "force_capacity_shift"] and not row["unexplained"]
    assert row["fit"]["heldout_corrected_nrmsd_pct"] < 1.5 * row["fit"]["heldout_noise_floor_nrmsd_pct"]
    assert all(s["rel_err"] < 0.05 for s in row["sizes"])


def test_generator_fatigue_follows_the_activation_of_the_moved_recruitment_curve():
    """A recruitment shift changes which fibres are recruited, so the generator's per-pulse fatigue
    accumulates alpha on the moved curve: a threshold 50 us lower recruits more and fatigues faster."""
    from dataclasses import replace

    from fes_gym.diagnose.generator import GEN_STEP_S, _apply
    from fes_gym.diagnose.models import delivered_activation_s

    leg = load_subject("S9R")
    t, pw = _bursts(30.0)
    sched = schedule(leg, t, pw, np.zeros_like(t), max_step_s=GEN_STEP_S)
    fat = {"effect": "fatigue", "form": "no_recovery", "tau_activation_s": 15.0, "mu_min": 0.4}
    shift = {"effect": "recruitment_shift", "form": "threshold", "threshold_shift_us": -50.0, "slope_factor": 1.0}
    g_nom = _apply(leg, sched, [fat])[1].gains
    g_moved = _apply(leg, sched, [shift, fat])[1].gains
    q = leg.quadriceps
    moved = replace(leg, quadriceps=replace(q, c3=q.c3 - 50.0 / leg.pw_max_us))
    cum_nom, cum_moved = (delivered_activation_s(m, sched.pw_q_pulses_us) for m in (leg, moved))
    assert cum_moved[-1] > 1.08 * cum_nom[-1]  # the lower threshold recruits > 8 % more over the session
    np.testing.assert_allclose(g_moved, 0.4 + 0.6 * np.exp(-cum_moved / 15.0), rtol=1e-12)
    np.testing.assert_allclose(g_nom, 0.4 + 0.6 * np.exp(-cum_nom / 15.0), rtol=1e-12)
    assert g_moved[-1] < g_nom[-1] - 0.01


def test_fitted_capacity_never_goes_below_zero():
    """A fatigue curvature below 1 (SPEC's floor mu_min below 0, never reached) may run the capacity down: it
    stops at 0 (no fibre left to fatigue) instead of turning the force negative; above 0 nothing changes."""
    leg = load_subject("S6L")
    t = np.arange(2001) / FS_HZ
    pw = np.full_like(t, 400.0)
    sched = schedule(leg, t, pw, np.zeros_like(t))
    steep = {"fatigue": {"loss_rate_per_s": 1.0, "curvature": 1 / 3, "recovery_per_s": 0.0}}
    mild = {"fatigue": {"loss_rate_per_s": 3.0 / 400.0, "curvature": 1 / 3, "recovery_per_s": 0.0}}
    theta, mu = simulate_effects(leg, sched, [steep, mild])
    assert mu.min() >= 0.0 and mu[0, -1] < 1e-9 and mu[0, 500] < 1e-9  # floor reached within 5 s
    assert np.all(np.diff(mu[0]) <= 1e-12)
    assert np.all(np.isfinite(theta)) and np.abs(theta[0, -200:] - theta[0, -1]).max() < 0.05  # no force left: at rest
    # the mild one stays on SPEC's curve, far above the floor: mu(t) = -2 + 3 exp(-integral of a / 400)
    assert 0.5 < mu[1, -1] < 0.95


@pytest.mark.slow
def test_passive_candidate_takes_a_cubic_and_fits_benchmark_case_13040(tmp_path):
    """shape -1 is the generator's pure cubic; case 13040 (S7L, 30 s: Fcm-only x2.61 and a cubic passive
    torque of 4.9 N m at 60 deg) was fitted with an exponential at 2.6x the noise floor before."""
    from fes_gym.model.passive import (
        PASSIVE_CUBIC,
        PASSIVE_MIX,
        passive_flex_torque,
    )
    from lab.diagnose.benchmark import plan, run_case

    p = load_subject("S7L").to_array()
    for theta in np.radians([-40.0, -10.0, 20.0, 60.0]):
        cubic = passive_flex_torque(theta, p, np.array([PASSIVE_CUBIC, 4.0, 0.5]))
        assert passive_flex_torque(theta, p, np.array([PASSIVE_MIX, 4.0, 0.3, -1.0])) == pytest.approx(cubic, rel=1e-12)
    row = run_case(plan(seed_base=13000)[40], tmp_path)
    assert row["forms"] == ["fcm_only", "cubic"] and not row["unexplained"]
    assert sorted(row["found"]) == ["force_capacity_shift", "passive_stiffness"]
    assert row["fit"]["heldout_corrected_nrmsd_pct"] < 1.2 * row["fit"]["heldout_noise_floor_nrmsd_pct"]
    assert all(s["rel_err"] < 0.05 for s in row["sizes"])


@pytest.mark.slow
def test_linear_fatigue_over_90_s_is_fitted_exactly_with_curvature_0():
    """The fatigue candidate's curvature c = 0 is a straight, linear loss (not a limit at a bound): a
    generated linear fatigue losing about 40 % over 90 s is fitted to the noise floor with c ~ 0, its
    rate (% per s of full stimulation) and the capacity at the end recovered, and said in words."""
    leg = load_subject("S7L")
    rng = np.random.default_rng(61)
    eff = {"effect": "fatigue", "form": "linear", "loss_per_activation_s": 0.022}
    case = make_case(rng, leg, [eff], 90.0, noise_deg=0.2)
    assert 0.35 < 1.0 - case.truth["capacity_end"] < 0.45
    d = core.diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    p = d.parameters
    assert d.effect == "fatigue" and not d.unexplained and _ratio(d) < 1.5
    assert p["curvature"] < 0.05 and p["loss_rate_per_s"] == pytest.approx(0.022, rel=0.03)
    assert p["capacity_end_pct"] == pytest.approx(100.0 * case.truth["capacity_end"], abs=1.0)
    assert "mu_min" not in p and "2.2 % of its force per s" in d.explanation and "a linear loss" in d.explanation
