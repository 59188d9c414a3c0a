"""The muscles' model in leg files and commands: ``muscle_model`` and the ``[ding.*]`` tables read and refused as
every other key, ``leg_text`` writing a leg that reads back equal, and ``simulate --muscle-model``."""

import math
import runpy
from dataclasses import fields, replace

import numpy as np
import pytest
from clitools import command, one_line_error

from fes_gym.cli.common import ArgumentParser, add_leg_options, leg_from_options
from fes_gym.io import read_protocol, write_protocol
from fes_gym.model.muscles import DingMuscle, with_muscle_model
from fes_gym.model.muscles.ding import ding_params_for
from fes_gym.simulator import simulate
from fes_gym.subjects import SubjectError, leg_from_text, leg_text, load_subject

main = runpy.run_module("fes_gym.simulate")["main"]  # as tests/test_simulate.py: the command without rebinding

GOOD = 'name = "P1"\nmass_kg = 70.0\nheight_m = 1.80\n[quadriceps]\nfcm_first_n = 250\nfcm_updated_n = 200\n'
DING = GOOD.replace("height_m", 'muscle_model = "ding"\nheight_m')


def reads_back(leg):
    """The leg ``leg_text`` writes, read back (its source set to the original's: the one value a file cannot hold)."""
    return replace(leg_from_text(leg_text(leg), "round trip"), source=leg.source)


def changed_ding(leg):
    """A Ding leg whose every Ding value differs from the plausible ones (a key the writer or reader dropped shows)."""
    def shifted(mus: DingMuscle, k: float) -> DingMuscle:
        return replace(mus, **{f.name: getattr(mus, f.name) * k for f in fields(DingMuscle)})

    dp = with_muscle_model(leg, "ding").muscle_model
    return replace(leg, muscle_model=replace(dp, quadriceps=shifted(dp.quadriceps, 1.1),
                                             hamstrings=shifted(dp.hamstrings, 0.9)), pw_min_us=None)


def test_a_huxley_leg_reads_back_equal_with_no_ding_lines():
    leg = load_subject("S7L")  # fcm_first_n 269 N, fcm_updated_n 100 N: both kept
    text = leg_text(leg)
    assert reads_back(leg) == leg
    assert "muscle_model" not in text and "[ding." not in text and "pw_min_us" not in text
    assert "fcm_first_n = 269.0" in text and "fcm_updated_n = 100.0" in text
    assert leg_from_text(text, "x").with_fcm("updated").quadriceps.fcm_n == 100.0


def test_a_huxley_leg_with_identified_values_reads_back_equal():
    leg = load_subject("S6L")
    fitted = replace(leg, quadriceps=replace(leg.quadriceps, c3=0.62, current_ma=30.0, delay_s=0.035,
                                             current_exponent=1.4),
                     hamstrings=replace(leg.hamstrings, uc_per_s=11.0), sensor_offset_deg=-2.5, notes='fit "a"',
                     pw_min_us=None)
    assert reads_back(fitted) == fitted
    # a threshold other than the one the loader derives is written, and kept
    explicit = replace(fitted, pw_min_us=150.0)
    assert "pw_min_us = 150.0" in leg_text(explicit) and reads_back(explicit).pw_min_us == 150.0


def test_a_ding_leg_reads_back_equal():
    leg = with_muscle_model(load_subject("S9R"), "ding")
    text = leg_text(leg)
    assert 'muscle_model = "ding"' in text and "[ding.quadriceps]" in text and "[ding.hamstrings]" in text
    back = reads_back(leg)
    assert back == leg and back.muscle_model.quadriceps.a_scale_n_per_s == pytest.approx(4920.0 * 126.0 / 248.0)
    assert back.pw_min_us == pytest.approx(131.405 - 194.138 * math.log(0.95))  # Ding's threshold, not Eq. 3's


@pytest.mark.parametrize("pw_min_us", [None, 300.0])
def test_a_ding_leg_with_changed_values_reads_back_equal(pw_min_us):
    leg = replace(changed_ding(load_subject("S6L")), pw_min_us=pw_min_us)
    back = reads_back(leg)
    assert back == leg
    assert back.muscle_model.quadriceps.pd0_us == pytest.approx(131.405 * 1.1)
    assert back.muscle_model.hamstrings.tau_fat_s == pytest.approx(127.0 * 0.9)
    expected = 300.0 if pw_min_us else 1.1 * (131.405 - 194.138 * math.log(0.95))  # the quadriceps' is higher
    assert back.pw_min_us == pytest.approx(expected)


def test_a_ding_file_takes_what_it_gives_and_plausible_values_for_the_rest():
    leg = leg_from_text(DING + "[ding.quadriceps]\npd0_us = 200\ntau1_s = 0.08\n", "file")
    plausible = ding_params_for(leg)
    q, h = leg.muscle_model.quadriceps, leg.muscle_model.hamstrings
    assert (q.pd0_us, q.tau1_s) == (200.0, 0.08)
    assert replace(q, pd0_us=plausible.quadriceps.pd0_us, tau1_s=plausible.quadriceps.tau1_s) == plausible.quadriceps
    assert q.a_scale_n_per_s == pytest.approx(4920.0 * 250.0 / 248.0)  # the first-identified Fcm
    assert h == plausible.hamstrings and h.a_scale_n_per_s == pytest.approx(4920.0 * 200.0 / 248.0)
    assert leg.pw_min_us == pytest.approx(200.0 - 194.138 * math.log(0.95))
    given = leg_from_text(DING.replace("height_m", "pw_min_us = 250\nheight_m"), "file")
    assert given.pw_min_us == 250.0
    assert leg_from_text(GOOD.replace("height_m", 'muscle_model = "huxley"\nheight_m'), "file").muscle_model is None


@pytest.mark.parametrize("text, message", [
    (GOOD.replace("height_m", 'muscle_model = "hill"\nheight_m'),
     "key 'muscle_model' = 'hill': must be one of huxley, ding"),
    (GOOD.replace("height_m", "muscle_model = 2\nheight_m"), "key 'muscle_model' = 2: must be one of huxley, ding"),
    (GOOD + "[ding.quadriceps]\npd0_us = 100\n", "key 'ding' ([ding.*] tables) in a leg whose muscle_model is "
                                                 "'huxley': it would be ignored"),
    (GOOD.replace("height_m", 'muscle_model = "huxley"\nheight_m') + "[ding.hamstrings]\n", "key 'ding'"),
    (DING + "[ding.quadriceps]\npd0_us = -1\n", "key 'ding.quadriceps.pd0_us' = -1: must be in [0, 1000] us"),
    (DING + "[ding.hamstrings]\na_scale_n_per_s = 0\n",
     "key 'ding.hamstrings.a_scale_n_per_s' = 0: must be in (0, 1e+06] N/s"),
    (DING + "[ding.quadriceps]\ntau_fat_s = 0.5\n", "key 'ding.quadriceps.tau_fat_s' = 0.5: must be in [1, 100000] s"),
    (DING + "[ding.quadriceps]\nalpha_a_per_s2 = 0.4\n", "key 'ding.quadriceps.alpha_a_per_s2' = 0.4"),
    (DING + "[ding.quadriceps]\nkm = \"low\"\n", "key 'ding.quadriceps.km' = 'low': must be a number"),
    (DING + "[ding.quadriceps]\nfcm_n = 300\n", "unknown key 'ding.quadriceps.fcm_n' (allowed: a_scale_n_per_s"),
    (DING + "[ding.biceps]\nkm = 0.1\n", "unknown key 'ding.biceps' (allowed: quadriceps, hamstrings)"),
    (DING.replace("height_m", "ding = 3\nheight_m"), "key 'ding' must be a table"),
    # a threshold of PD0 500 us puts Ding's PW_min above PW_max
    (DING + "[ding.quadriceps]\npd0_us = 500\n", "key 'pw_min_us' = 509.958: must be below pw_max_us = 420"),
])
def test_wrong_muscle_keys_are_refused(tmp_path, text, message):
    path = tmp_path / "leg.toml"
    path.write_text(text)
    with pytest.raises(SubjectError) as err:
        load_subject(str(path))
    assert message in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)


def test_only_a_command_that_asks_takes_muscle_model():
    plain, opted = ArgumentParser(prog="p"), ArgumentParser(prog="q")
    add_leg_options(plain)
    add_leg_options(opted, muscle_model=True)
    with pytest.raises(SystemExit):
        plain.parse_args(["--muscle-model", "ding"])
    args = opted.parse_args(["--muscle-model", "ding"])
    assert leg_from_options(args, "S6L", "first") == with_muscle_model(load_subject("S6L"), "ding")
    assert leg_from_options(opted.parse_args([]), "S6L", "first") == load_subject("S6L")  # default: the leg's own
    assert leg_from_options(plain.parse_args([]), "S6L", "updated") == load_subject("S6L", "updated")


@pytest.fixture
def protocol(tmp_path):
    t = np.round(np.arange(0.0, 3.0, 0.01), 6)
    pw_q = np.where((t > 0.5) & (t < 1.5), 300.0, 0.0)
    pw_h = np.where((t > 2.0) & (t < 2.5), 250.0, 0.0)
    path = tmp_path / "proto.csv"
    write_protocol(path, t, pw_q, pw_h)
    return path, t, pw_q, pw_h


def simulated(tmp_path, protocol, *options):
    out = tmp_path / f"sim_{len(list(tmp_path.glob('sim_*.csv')))}.csv"  # each run its own output
    done = command(str(protocol[0]), *options, "--out", str(out), cwd=tmp_path, module="fes_gym.simulate")
    assert done.returncode == 0, done.stderr
    return read_protocol(out)


def test_simulate_with_dings_muscles(tmp_path, protocol):
    _, t, pw_q, pw_h = protocol
    ding = simulated(tmp_path, protocol, "--subject", "S6L", "--muscle-model", "ding")
    huxley = simulated(tmp_path, protocol, "--subject", "S6L")
    assert ding.metadata["muscle_model"] == "ding" and huxley.metadata["muscle_model"] == "huxley"
    expected = simulate(with_muscle_model(load_subject("S6L"), "ding"), t, pw_q, pw_h).theta_deg
    assert np.max(np.abs(ding.knee_angle_deg - expected)) < 1e-4  # the CSV's 5 decimals
    assert np.max(np.abs(ding.knee_angle_deg - huxley.knee_angle_deg)) > 5.0
    assert ding.knee_angle_deg.min() < 80.0  # the quadriceps burst extends the knee
    named = simulated(tmp_path, protocol, "--subject", "S6L", "--muscle-model", "huxley")
    np.testing.assert_array_equal(named.knee_angle_deg, huxley.knee_angle_deg)


def test_simulate_refuses_an_unknown_muscle_model(tmp_path, protocol):
    done = command(str(protocol[0]), "--subject", "S6L", "--muscle-model", "hill", "--out", str(tmp_path / "o.csv"),
                   cwd=tmp_path, module="fes_gym.simulate")
    one_line_error(done, 2, "argument --muscle-model: invalid choice: 'hill'")
    assert not (tmp_path / "o.csv").exists()


def test_simulate_a_ding_leg_file(tmp_path, protocol):
    _, t, pw_q, pw_h = protocol
    leg = changed_ding(load_subject("S6L"))
    path = tmp_path / "ding_leg.toml"
    path.write_text(leg_text(leg))
    sim = simulated(tmp_path, protocol, "--subject", str(path))
    assert sim.metadata["muscle_model"] == "ding"
    expected = simulate(leg, t, pw_q, pw_h).theta_deg
    assert np.max(np.abs(sim.knee_angle_deg - expected)) < 1e-4
    # the file's own values, not the plausible ones the option gives a Huxley leg
    plausible = simulate(with_muscle_model(load_subject("S6L"), "ding"), t, pw_q, pw_h).theta_deg
    assert np.max(np.abs(sim.knee_angle_deg - plausible)) > 1.0
    huxley = simulated(tmp_path, protocol, "--subject", str(path), "--muscle-model", "huxley")
    assert huxley.metadata["muscle_model"] == "huxley"
    expected = simulate(load_subject("S6L"), t, pw_q, pw_h).theta_deg
    assert np.max(np.abs(huxley.knee_angle_deg - expected)) < 1e-4
