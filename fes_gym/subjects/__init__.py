"""The legs of the seed, one TOML file each, loaded into validated ``LegParams``.

A leg file needs ``name``, ``mass_kg``, ``height_m`` and ``[quadriceps] fcm_first_n, fcm_updated_n``;
every other value comes from SPEC 3's formulas and plausible values unless the file overrides it:

- top level: ``notes``, ``theta0_deg``, ``pw_max_us`` (the leg's safety limit, <= 420 us),
  ``pw_scale_us`` (Eq. 3's PW normalisation, default 420 us), ``pw_min_us`` (stimulation threshold: no
  pattern delivers a pulse below it; default the PW at which Eq. 3 recruits 5 %, ~56 us), ``frequency_hz``
  (10-100 Hz, default 20), ``sensor_offset_deg`` (the angle sensor reads the knee angle plus this; default 0)
- ``[joint]``: ``viscosity_nms``, ``inertia_kgm2``, ``static_torque_nm``
- ``[quadriceps]`` and ``[hamstrings]`` (whose force is ``fcm_n``, default 200 N): ``moment_arm_m``,
  ``lext_m``, ``lc0_m``, ``l0_m``, ``kcm_per_fcm``, ``ks_n_per_m``, ``uc_per_s``, ``ur_per_s``,
  ``tau_c_s``, ``tau_r_s``, ``b``, ``c1``, ``c2``, ``c3``, and what an identification adds: ``delay_s``
  (electromechanical delay, default 0), ``current_ma`` (the current Eq. 3's curve refers to; default none:
  currents are ignored), ``current_exponent`` (a pulse at I recruits like one of PW (I / current_ma)^exponent;
  default 1, the charge)
- ``muscle_model``: the muscles' model, ``"huxley"`` (the paper's, SPEC 2; default) or ``"ding"`` (Ding's,
  ``fes_gym.model.muscles.ding``); for Ding's, ``[ding.quadriceps]`` and ``[ding.hamstrings]``:
  ``a_scale_n_per_s``, ``pd0_us``, ``pdt_us``, ``tau_c_s``, ``r0_km_offset``, ``tau1_s``, ``tau2_s``, ``km``,
  ``alpha_a_per_s2``, ``alpha_tau1_per_n``, ``alpha_km_per_s_n``, ``tau_fat_s`` (default: the papers' values
  scaled to the muscle's Fcm, ``ding_params_for``; PW_min defaults to Ding's threshold). The knee, geometry,
  delays and currents above are the leg's under either model.

Unknown keys are refused (a typo must not silently fall back to a default). ``leg_text`` writes a leg as a file.
"""

from __future__ import annotations

import json
import math
import os
import stat
from collections.abc import Sequence
from dataclasses import replace
from numbers import Real
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from fes_gym.errors import InputError
from fes_gym.io import unreadable
from fes_gym.model.limits import CURRENT_RANGE_MA, FCM_NOTE, check_range
from fes_gym.model.muscles import DingParams, ding_params_for, muscle_model_of
from fes_gym.model.params import (
    FCM_RANGE_N,
    FREQUENCY_RANGE_HZ,
    HEIGHT_RANGE_M,
    MASS_RANGE_KG,
    PW_SAFETY_LIMIT_US,
    PW_SCALE_RANGE_US,
    PW_SCALE_US,
    LegParams,
    anthropometric_leg,
)

SUBJECT_DIR = Path(__file__).parent
SUBJECTS = ("S6L", "S7L", "S9R", "S9L", "S10R")
# The seed's Table 2: NRMSD (%) of the synthesised pattern on each leg with the firstly identified and the
# updated model (its Fcm values are each leg file's fcm_first_n and fcm_updated_n)
TABLE2_NRMSD_PCT = {"S6L": (8.46, 8.46), "S7L": (42.9, 21.6), "S9R": (55.9, 13.2), "S9L": (13.5, 9.38),
                    "S10R": (36.6, 17.2)}


MAX_DELAY_S = 1.0  # no electromechanical delay of a muscle comes near (plausible bound)
MAX_SENSOR_OFFSET_DEG = 90.0  # an angle sensor further off is mounted on something else (plausible bound)


class SubjectError(ValueError):
    """A leg file or name that cannot be used; the message names the file, key and value."""


def _within(lo: float, hi: float, unit: str = "", lo_open: bool = False):
    """A check of a value in [lo, hi] (``lo_open``: (lo, hi]) and its words. Where no physics sets them, the bounds
    are plausible ones, far beyond any human knee's value: a typo (1e308, another unit) is refused, never simulated."""
    return ((lambda v: (v > lo if lo_open else v >= lo) and v <= hi),
            f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]" + (f" {unit}" if unit else ""))


# key -> (check, description of the allowed values)
_MUSCLE_KEYS = {
    "moment_arm_m": _within(0, 0.2, "m", lo_open=True),
    "lext_m": _within(0, 2.0, "m", lo_open=True),
    "lc0_m": _within(0, 2.0, "m", lo_open=True),
    "l0_m": _within(0, 2.0, "m", lo_open=True),
    "kcm_per_fcm": _within(0, 1e3, lo_open=True),
    "ks_n_per_m": _within(0, 1e7, "N/m", lo_open=True),
    "uc_per_s": _within(0, 1e3, "1/s", lo_open=True),
    "ur_per_s": _within(0, 1e3, "1/s", lo_open=True),
    "tau_c_s": _within(1e-4, 1.0, "s"),  # below 0.1 ms a calcium phase is no dynamics the grid resolves
    "tau_r_s": _within(1e-4, 1.0, "s"),
    "b": _within(0.01, 10.0),  # a narrower force-length curve is force at one strain only
    "c1": _within(0, 1, lo_open=True),
    "c2": _within(0, 1e3, lo_open=True),
    # the half point as a fraction of pw_scale_us, up to 2x it: the range identify fits (a weak muscle recorded up to
    # 1000 us), so that every leg file identify writes loads
    "c3": _within(0, 2.0, "(fraction of pw_scale_us)", lo_open=True),
    "delay_s": _within(0, MAX_DELAY_S, "s"),
    "current_ma": _within(1.0, CURRENT_RANGE_MA[1], "mA"),  # a curve recorded at under 1 mA recruits nothing
    "current_exponent": _within(0, 10.0),
}
_TOP_KEYS = {
    "mass_kg": (lambda v: MASS_RANGE_KG[0] <= v <= MASS_RANGE_KG[1],
                f"in [{MASS_RANGE_KG[0]:g}, {MASS_RANGE_KG[1]:g}] kg (a human body mass)"),
    "height_m": (lambda v: HEIGHT_RANGE_M[0] <= v <= HEIGHT_RANGE_M[1],
                 f"in [{HEIGHT_RANGE_M[0]:g}, {HEIGHT_RANGE_M[1]:g}] m (a human height)"),
    "theta0_deg": (lambda v: 0 < v < 180, "in (0, 180)"),
    "pw_max_us": (lambda v: 0 < v <= PW_SAFETY_LIMIT_US, f"in (0, {PW_SAFETY_LIMIT_US:g}] us (patient-safety limit)"),
    "pw_scale_us": (lambda v: PW_SCALE_RANGE_US[0] <= v <= PW_SCALE_RANGE_US[1],
                    f"in [{PW_SCALE_RANGE_US[0]:g}, {PW_SCALE_RANGE_US[1]:g}] us (below 10 us: a value in ms?)"),
    "pw_min_us": (lambda v: v > 0, "> 0 and below pw_max_us"),
    "frequency_hz": (lambda v: FREQUENCY_RANGE_HZ[0] <= v <= FREQUENCY_RANGE_HZ[1],
                     f"in [{FREQUENCY_RANGE_HZ[0]:g}, {FREQUENCY_RANGE_HZ[1]:g}] Hz"),
    "sensor_offset_deg": (lambda v: abs(v) <= MAX_SENSOR_OFFSET_DEG, f"in [-{MAX_SENSOR_OFFSET_DEG:g}, "
                                                                     f"{MAX_SENSOR_OFFSET_DEG:g}] deg"),
}
_JOINT_KEYS = {
    "viscosity_nms": _within(0, 1e3, "N m s/rad"),
    "inertia_kgm2": _within(0, 100.0, "kg m^2", lo_open=True),
    "static_torque_nm": _within(0, 1e4, "N m", lo_open=True),
}
_FCM_KEY = (lambda v: FCM_RANGE_N[0] <= v <= FCM_RANGE_N[1], f"in [{FCM_RANGE_N[0]:g}, {FCM_RANGE_N[1]:g}] N")
_QUAD_KEYS = {"fcm_first_n": _FCM_KEY, "fcm_updated_n": _FCM_KEY, **_MUSCLE_KEYS}
_HAM_KEYS = {"fcm_n": _FCM_KEY, **_MUSCLE_KEYS}
_SECTIONS = {"joint": _JOINT_KEYS, "quadriceps": _QUAD_KEYS, "hamstrings": _HAM_KEYS}
FILE_MUSCLE_MODELS = ("huxley", "ding")  # the muscle models a leg file holds (their tables below)
# [ding.quadriceps], [ding.hamstrings]: the fields of Ding's muscle (``ding.params.MUSCLE_KEYS``; units in the names;
# the papers' values lie well inside)
_DING_KEYS = {
    "a_scale_n_per_s": _within(0, 1e6, "N/s", lo_open=True),
    "pd0_us": _within(0, 1000.0, "us"),
    "pdt_us": _within(0, 5000.0, "us", lo_open=True),
    "tau_c_s": _within(1e-4, 1.0, "s"),  # as the Huxley muscle's: below 0.1 ms no dynamics the grid resolves
    "r0_km_offset": _within(0, 10.0),
    "tau1_s": _within(0, 5.0, "s", lo_open=True),
    "tau2_s": _within(0, 5.0, "s"),
    "km": _within(0, 10.0, lo_open=True),
    "alpha_a_per_s2": _within(-100.0, 0, "1/s^2"),  # force lowers A, never raises it
    "alpha_tau1_per_n": _within(0, 1.0, "1/N"),
    "alpha_km_per_s_n": _within(0, 1.0, "1/(s N)"),
    "tau_fat_s": _within(1.0, 1e5, "s"),
}
_MUSCLES = ("quadriceps", "hamstrings")
_REQUIRED = ("name", "mass_kg", "height_m", "quadriceps.fcm_first_n", "quadriceps.fcm_updated_n")


def _number(src: str, key: str, value, check) -> float:
    ok, allowed = check
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SubjectError(f"{src}: key '{key}' = {value!r}: must be a number")
    if not math.isfinite(value) or not ok(value):
        raise SubjectError(f"{src}: key '{key}' = {value!r}: must be {allowed}")
    return float(value)


def check_leg_name(what: str, name: str) -> str:
    """A leg's name names output files: no path characters, no control characters, not only dots."""
    if any(c in name for c in '/\\:') or not name.isprintable() or name.strip(" .") == "":
        raise SubjectError(f"{what} = {name!r}: must not hold '/', '\\', ':' or control characters, nor be only dots "
                           "(it names output files)")
    return name


def _table(src: str, key: str, value, keys: dict) -> dict[str, float]:
    """The numbers of the table ``key``, each checked by ``keys``."""
    if not isinstance(value, dict):
        raise SubjectError(f"{src}: key '{key}' must be a table ([{key}])")
    numbers = {}
    for sub, v in value.items():
        if sub not in keys:
            raise SubjectError(f"{src}: unknown key '{key}.{sub}' (allowed: {', '.join(keys)})")
        numbers[sub] = _number(src, f"{key}.{sub}", v, keys[sub])
    return numbers


def _ding_tables(src: str, value) -> dict[str, dict[str, float]]:
    """``[ding.quadriceps]`` and ``[ding.hamstrings]``: muscle -> its given values."""
    if not isinstance(value, dict):
        raise SubjectError(f"{src}: key 'ding' must be a table ([ding.quadriceps], [ding.hamstrings])")
    tables = {}
    for muscle, table in value.items():
        if muscle not in _MUSCLES:
            raise SubjectError(f"{src}: unknown key 'ding.{muscle}' (allowed: {', '.join(_MUSCLES)})")
        tables[muscle] = _table(src, f"ding.{muscle}", table, _DING_KEYS)
    return tables


def _check_muscle_model(src: str, value) -> None:
    """A leg file's ``muscle_model``: one whose tables it can hold (another would load as Huxley's muscles)."""
    if not isinstance(value, str) or value not in FILE_MUSCLE_MODELS:
        raise SubjectError(f"{src}: key 'muscle_model' = {value!r}: must be one of {', '.join(FILE_MUSCLE_MODELS)} "
                           "(the models leg files hold)")


def _parse(src: str, data: dict) -> LegParams:
    top, sections, ding = {}, {}, {}
    model = data.get("muscle_model", "huxley")
    for key, value in data.items():
        if key in ("name", "notes"):
            if not isinstance(value, str):
                raise SubjectError(f"{src}: key '{key}' = {value!r}: must be a string")
        elif key == "muscle_model":
            _check_muscle_model(src, value)
        elif key == "ding":
            if model != "ding":
                raise SubjectError(f"{src}: key 'ding' ([ding.*] tables) in a leg whose muscle_model is {model!r}: "
                                   "it would be ignored (give muscle_model = \"ding\" or remove the tables)")
            ding = _ding_tables(src, value)
        elif key in _SECTIONS:
            sections[key] = _table(src, key, value, _SECTIONS[key])
        elif key in _TOP_KEYS:
            top[key] = _number(src, key, value, _TOP_KEYS[key])
        else:
            allowed = ", ".join(["name", "notes", "muscle_model", "ding", *_TOP_KEYS, *_SECTIONS])
            raise SubjectError(f"{src}: unknown key '{key}' (allowed: {allowed})")
    for key in _REQUIRED:
        sec, _, sub = key.rpartition(".")
        table = data.get(sec, {}) if sec else data
        if not isinstance(table, dict) or sub not in table:
            raise SubjectError(f"{src}: missing key '{key}'")
    if not data["name"].strip():
        raise SubjectError(f"{src}: key 'name' = {data['name']!r}: must not be empty")
    check_leg_name(f"{src}: key 'name'", data["name"])
    quad = sections["quadriceps"]
    ham = sections.get("hamstrings", {})
    try:
        leg = anthropometric_leg(
            data["name"].strip(),
            top["mass_kg"],
            top["height_m"],
            quad.pop("fcm_first_n"),
            quad.pop("fcm_updated_n"),
            hamstrings_fcm_n=ham.pop("fcm_n", 200.0),
            r1_m=quad.get("moment_arm_m", 0.050),
            r2_m=ham.get("moment_arm_m", 0.030),
            theta0_deg=top.get("theta0_deg", 90.0),
            pw_max_us=top.get("pw_max_us", PW_SAFETY_LIMIT_US),
            pw_scale_us=top.get("pw_scale_us", PW_SCALE_US),
            pw_min_us=top.get("pw_min_us"),
            frequency_hz=top.get("frequency_hz", 20.0),
            quadriceps=quad,
            hamstrings=ham,
            source=src,
            notes=data.get("notes", ""),
            **sections.get("joint", {}),
        )
    except ValueError as exc:  # no default threshold for this recruitment curve
        raise SubjectError(f"{src}: {exc}") from None
    leg = replace(leg, sensor_offset_deg=top.get("sensor_offset_deg", 0.0))
    if model == "ding":
        leg = _with_ding(leg, ding, top.get("pw_min_us"))
    _check_consistent(src, leg)
    return leg


def _with_ding(leg: LegParams, given: dict[str, dict[str, float]], pw_min_us: float | None) -> LegParams:
    """The leg with Ding's muscles: the values the file gives, the others plausible ones scaled to this leg's
    forces; pw_min_us None (not in the file): LegParams takes Ding's own threshold."""
    plausible = ding_params_for(leg)
    muscles = {m: replace(getattr(plausible, m), **given.get(m, {})) for m in _MUSCLES}
    return replace(leg, muscle_model=DingParams(**muscles), pw_min_us=pw_min_us)


def _check_consistent(src: str, leg: LegParams) -> None:
    """The checks that need more than one key."""
    if not leg.pw_min_us < leg.pw_max_us:
        raise SubjectError(f"{src}: key 'pw_min_us' = {leg.pw_min_us:g}: must be below pw_max_us = "
                           f"{leg.pw_max_us:g}")
    for label, m in (("quadriceps", leg.quadriceps), ("hamstrings", leg.hamstrings)):
        if m.l0_m <= m.lc0_m:
            raise SubjectError(f"{src}: key '{label}.l0_m' = {m.l0_m:g}: must exceed lc0_m = {m.lc0_m:g} "
                               "(tendon length > 0)")


def _derived_pw_min_us(leg: LegParams) -> float | None:
    """The PW_min the loader derives for the leg's muscles when its file gives none (None: it derives none)."""
    try:
        return replace(leg, pw_min_us=None).pw_min_us
    except ValueError:  # a recruitment curve that never reaches the threshold
        return None


def leg_text(leg: LegParams, comments: Sequence[str] = ()) -> str:
    """A SPEC 3 leg file holding every value of ``leg`` explicitly: ``leg_from_text`` reads back an equal leg (its
    ``source`` aside; the quadriceps Fcm in force is the file's fcm_first_n, as the loader takes it). PW_min is
    written where it is not what the loader derives from the muscles. ``comments``: the file's head lines
    (without '# '; default: one naming the leg)."""
    lines = [f"# {line}" for line in comments or [f"Leg {leg.name}, every value explicit (SPEC 3)."]]
    lines.append(f"name = {json.dumps(leg.name)}")
    if leg.notes:
        lines.append(f"notes = {json.dumps(leg.notes)}")
    top = {"mass_kg": leg.mass_kg, "height_m": leg.height_m, "theta0_deg": math.degrees(leg.theta0_rad),
           "pw_max_us": min(leg.pw_max_us, PW_SAFETY_LIMIT_US), "pw_scale_us": leg.pw_scale_us}
    if leg.pw_min_us != _derived_pw_min_us(leg):
        top["pw_min_us"] = leg.pw_min_us
    top.update(frequency_hz=leg.frequency_hz, sensor_offset_deg=leg.sensor_offset_deg)
    lines += [f"{k} = {float(v)!r}" for k, v in top.items()]
    model = muscle_model_of(leg)
    if model.name not in FILE_MUSCLE_MODELS:  # its tables would be refused on reading
        raise ValueError(f"leg {leg.name}: a leg file holds {' or '.join(FILE_MUSCLE_MODELS)} muscles, not the "
                         f"{model.name} model's")
    if leg.muscle_model is not None:
        lines.append(f"muscle_model = {json.dumps(model.name)}")
    lines += ["", "[joint]", f"inertia_kgm2 = {float(leg.inertia_kgm2)!r}",
              f"static_torque_nm = {float(leg.static_torque_nm)!r}", f"viscosity_nms = {float(leg.viscosity_nms)!r}"]
    for m in _MUSCLES:
        mus = getattr(leg, m)
        lines += ["", f"[{m}]"]
        if m == "quadriceps":
            lines += [f"fcm_first_n = {float(mus.fcm_n)!r}", f"fcm_updated_n = {float(leg.fcm_updated_n)!r}"]
        else:
            lines.append(f"fcm_n = {float(mus.fcm_n)!r}")
        lines += [f"{k} = {float(getattr(mus, k))!r}" for k in _MUSCLE_KEYS if k != "current_ma"]
        if mus.current_ma is not None:
            lines.append(f"current_ma = {float(mus.current_ma)!r}")
    if leg.muscle_model is not None:
        for m in _MUSCLES:
            mus = getattr(leg.muscle_model, m)
            lines += ["", f"[{model.name}.{m}]"] + [f"{k} = {float(getattr(mus, k))!r}" for k in model.file_keys]
    return "\n".join(lines) + "\n"


def leg_from_text(text: str, src: str) -> LegParams:
    """The leg a SPEC 3 file's ``text`` holds (``src`` names it in messages), checked as ``load_subject`` checks it."""
    try:
        return _parse(src, tomllib.loads(text))
    except tomllib.TOMLDecodeError as exc:
        raise SubjectError(f"{src}: not valid TOML: {exc}") from None


def load_subject(subject: str | Path | LegParams, fcm: str | float = "first") -> LegParams:
    """A leg by name (``"S6L"``), by path to a TOML file, or a ``LegParams`` passed through;
    ``fcm`` selects the quadriceps Fcm: ``"first"`` (identified), ``"updated"`` (validation day) or N, in the range
    the commands' ``--fcm`` takes."""
    if isinstance(fcm, Real) and not isinstance(fcm, bool):
        try:
            check_range("fcm", fcm, FCM_RANGE_N, "N", FCM_NOTE)
        except InputError as exc:
            raise SubjectError(str(exc)) from None
    if isinstance(subject, LegParams):
        return subject.with_fcm(fcm)
    name = str(subject)
    path = SUBJECT_DIR / f"{name}.toml" if name in SUBJECTS else Path(name)
    unknown = SubjectError(f"unknown subject {name!r}: give one of {', '.join(SUBJECTS)} or the path of an existing "
                           ".toml leg file")
    if not path.suffix == ".toml":
        raise unknown
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # a folder, or a FIFO that reading would block on
            raise SubjectError(f"{path}: not a regular file (a leg file is a .toml file)")
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # a BOM accepted, as in CSVs
    except FileNotFoundError:
        raise unknown from None
    except OSError as exc:  # a symlink loop, a file that cannot be read
        raise SubjectError(unreadable(path, exc)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SubjectError(f"{path}: not valid TOML: {exc}") from None
    leg = _parse(str(path), data)
    try:
        return leg.with_fcm(fcm)
    except ValueError as exc:
        raise SubjectError(str(exc)) from None
