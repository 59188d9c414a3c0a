"""Leg files: SPEC 3 values, fcm selection, user legs, and refusal of wrong files."""

import math

import pytest

from fes_gym import SUBJECTS, load_subject
from fes_gym.subjects import SubjectError

# SPEC 3 table: J, K, quad Fcm first/updated, Lq_ext, Lc0 q, L0 q, Lh_ext, Lc0 h, L0 h
TABLE = {
    "S6L": (0.2198, 6.974, 270, 270, 0.4394, 0.0901, 0.4830, 0.4225, 0.1000, 0.3989),
    "S7L": (0.2459, 7.666, 269, 100, 0.4472, 0.0917, 0.4908, 0.4300, 0.1018, 0.4064),
    "S9R": (0.3521, 9.884, 126, 400, 0.4966, 0.1018, 0.5402, 0.4775, 0.1131, 0.4539),
    "S9L": (0.3521, 9.884, 500, 420, 0.4966, 0.1018, 0.5402, 0.4775, 0.1131, 0.4539),
    "S10R": (0.3535, 10.833, 300, 100, 0.4550, 0.0933, 0.4986, 0.4375, 0.1036, 0.4139),
}


@pytest.mark.parametrize("name", SUBJECTS)
def test_legs_match_spec_table(name):
    j, k, f1, f2, lq, lcq, l0q, lh, lch, l0h = TABLE[name]
    leg = load_subject(name)
    assert leg.name == name
    assert leg.inertia_kgm2 == pytest.approx(j, abs=6e-5)
    assert leg.static_torque_nm == pytest.approx(k, abs=6e-4)
    q, h = leg.quadriceps, leg.hamstrings
    assert (q.fcm_n, leg.fcm_first_n, leg.fcm_updated_n) == (f1, f1, f2)
    for got, want in ((q.lext_m, lq), (q.lc0_m, lcq), (q.l0_m, l0q), (h.lext_m, lh), (h.lc0_m, lch), (h.l0_m, l0h)):
        assert got == pytest.approx(want, abs=6e-5)
    assert h.fcm_n == 200.0 and q.moment_arm_m == 0.05 and h.moment_arm_m == 0.03
    assert q.kcm_n_per_m == pytest.approx(10 * f1 / q.lc0_m)
    assert leg.pw_max_us == 420.0 and leg.frequency_hz == 20.0 and leg.theta0_rad == pytest.approx(math.pi / 2)
    assert load_subject(name, fcm="updated").quadriceps.fcm_n == f2


def test_fcm_choices():
    leg = load_subject("S9R", fcm=333.0)
    assert leg.quadriceps.fcm_n == 333.0 and leg.fcm_first_n == 126.0
    assert load_subject(leg, fcm="first").quadriceps.fcm_n == 126.0
    with pytest.raises(SubjectError, match="fcm"):
        load_subject("S6L", fcm="latest")


def write(tmp_path, text, name="leg.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = 'name = "P1"\nmass_kg = 70.0\nheight_m = 1.80\n[quadriceps]\nfcm_first_n = 250\nfcm_updated_n = 200\n'


def test_user_leg_file_with_overrides(tmp_path):
    path = write(tmp_path, GOOD + "c3 = 0.4\n[hamstrings]\nfcm_n = 150\n[joint]\nviscosity_nms = 0.8\n")
    leg = load_subject(path)
    assert leg.name == "P1" and leg.quadriceps.c3 == 0.4 and leg.hamstrings.fcm_n == 150
    assert leg.viscosity_nms == 0.8 and leg.inertia_kgm2 == pytest.approx(0.057 * 70 * (0.668 * 0.246 * 1.8) ** 2)
    assert load_subject(str(path), fcm="updated").quadriceps.fcm_n == 200


@pytest.mark.parametrize(
    "text, message",
    [
        (GOOD.replace('name = "P1"\n', ""), "missing key 'name'"),
        (GOOD.replace("fcm_updated_n = 200\n", ""), "missing key 'quadriceps.fcm_updated_n'"),
        (GOOD.replace("mass_kg = 70.0", "mass_kg = -70.0"), "key 'mass_kg' = -70.0: must be in [10, 300] kg"),
        (GOOD.replace("mass_kg = 70.0", 'mass_kg = "heavy"'), "key 'mass_kg' = 'heavy': must be a number"),
        (GOOD.replace("height_m", "pw_max_us = 500\nheight_m"),
         "key 'pw_max_us' = 500: must be in (0, 420] us"),
        (GOOD + "fcm_n = 3\n", "unknown key 'quadriceps.fcm_n'"),
        (GOOD.replace("mass_kg", "weight_kg"), "unknown key 'weight_kg'"),
        (GOOD.replace("height_m", "frequency_hz = 5\nheight_m"), "key 'frequency_hz' = 5: must be in [10, 100] Hz"),
        (GOOD.replace("height_m", "frequency_hz = 120.0\nheight_m"),
         "key 'frequency_hz' = 120.0: must be in [10, 100] Hz"),
        (GOOD.replace("height_m", "pw_scale_us = 0\nheight_m"), "key 'pw_scale_us' = 0: must be in [10, 1000] us"),
        (GOOD + "c3 = 2.5\n", "key 'quadriceps.c3' = 2.5: must be in (0, 2] (fraction of pw_scale_us)"),
        (GOOD + "fcm_first_n = 1\n", "not valid TOML"),
        (GOOD + "l0_m = 0.01\n", "key 'quadriceps.l0_m' = 0.01: must exceed lc0_m"),
    ],
)
def test_wrong_leg_files_are_refused(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(SubjectError) as err:
        load_subject(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_unknown_subject_lists_the_legs():
    with pytest.raises(SubjectError, match="S6L, S7L, S9R, S9L, S10R"):
        load_subject("S8L")


def test_recruitment_scale_is_a_leg_parameter_apart_from_the_safety_limit(tmp_path):
    from fes_gym.model.layout import PW_MAX, PW_SCALE

    p = load_subject("S6L").to_array()
    assert p[PW_SCALE] == 420.0 and p[PW_MAX] == 420.0  # the paper's legs: both 420 us
    leg = load_subject(write(tmp_path, GOOD.replace("height_m", "pw_scale_us = 600\npw_max_us = 300\nheight_m")))
    assert (leg.pw_scale_us, leg.pw_max_us) == (600.0, 300.0)
    assert leg.to_array()[PW_SCALE] == 600.0 and leg.to_array()[PW_MAX] == 300.0
    assert load_subject(write(tmp_path, GOOD.replace("height_m", "frequency_hz = 33.3\nheight_m"))).frequency_hz == 33.3


def test_every_value_identify_may_fit_loads(tmp_path):
    """What identify writes it can load: each fitted muscle parameter at either end of identify's range (a half point
    c3 above ~1.2 x pw_scale_us puts the derived PW_min above the 420 us limit: such a leg is refused for that)."""
    from fes_gym.identify import MUSCLE_PARAMETERS

    for name in ("c2", "c3", "uc_per_s", "ur_per_s", "delay_s", "current_exponent"):
        for value in MUSCLE_PARAMETERS[name][1:]:
            if name == "c3" and value > 1.0:
                value = 1.1  # beyond 1 (the old limit), below where PW_min would pass PW_max
            path = tmp_path / f"{name}_{value}.toml"
            path.write_text(GOOD + f"{name} = {value}\n")
            assert getattr(load_subject(str(path)).quadriceps, name) == value
