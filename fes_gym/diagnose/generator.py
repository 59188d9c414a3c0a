"""Recordings with concealed effects, to prove the diagnosis.

Random quadriceps pulse trains at varied PW on any leg, one or two SPEC 6 effects at realistic sizes
(or none), in the candidates' forms *and in other forms* (a fatigue without recovery, a linear
fatigue, a saturating potentiation staircase, a capacity shift that leaves Kcm alone, a recruitment
shift that also changes the slope, a delay on the pulse grid; the passive candidate's shape spans the
sinh, one-sided exponential and cubic passive torques drawn here),
then sensor noise of 0.2-0.5 deg, 100 Hz sampling and the seed's 4th-order 30 Hz Butterworth
(forward-backward by default; ``filter_kind`` 'causal' applies it once, as a real-time chain would, and
'none' leaves the noise white). Some protocols also stimulate the hamstrings. The truth goes to a separate
JSON file; the CSV says nothing but the leg and frequency.
The diagnosis never imports this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import signal

from fes_gym.cli.common import ArgumentParser, Outputs, finite_float, int_in, run
from fes_gym.diagnose.core import MIN_RECORDING_S
from fes_gym.diagnose.effects import CANDIDATES, Effect, TruthInputs
from fes_gym.diagnose.models import delivered_activation_s, schedule, simulate_effects
from fes_gym.io import json_text, write_protocol
from fes_gym.model import LegParams
from fes_gym.model.layout import FCM, QUAD
from fes_gym.model.passive import passive_flex_torque
from fes_gym.model.terms import TERM_ACT_VELOCITY, TERM_COULOMB, TERM_EXTENSION_ABOVE, TERM_EXTENSION_STOP
from fes_gym.simulator import simulate

FS_HZ = 100.0
FILTER_HZ = 30.0
GEN_STEP_S = 2.5e-3  # the simulator's own step: the truth is made at full accuracy
FORMS = {name: e.forms for name, e in CANDIDATES.items()}  # the drawn forms of every effect


@dataclass
class Case:
    """A generated recording and its truth."""

    leg: LegParams
    t_s: np.ndarray
    pw_q_us: np.ndarray
    pw_h_us: np.ndarray
    measured_deg: np.ndarray
    clean_deg: np.ndarray  # the angle with the effects, before noise
    nominal_deg: np.ndarray  # the leg's model without them
    truth: dict


def random_protocol(rng: np.random.Generator, duration_s: float, pw_max_us: float = 420.0,
                    rest_s: tuple[float, float] = (1.0, 3.0)) -> np.ndarray:
    """Quadriceps bursts of 1.5-4 s at 150-420 us (flat, trapezoid or two-level), rests of ``rest_s`` (s)."""
    t = np.arange(int(round(duration_s * FS_HZ)) + 1) / FS_HZ
    pw = np.zeros_like(t)
    start = rng.uniform(0.5, 1.5)
    while start < duration_s - 1.0:
        length = min(rng.uniform(1.5, 4.0), duration_s - start)
        sel = (t >= start) & (t < start + length)
        level = rng.uniform(150.0, pw_max_us)
        kind = rng.integers(3)
        if kind == 0:
            pw[sel] = level
        elif kind == 1:
            ramp = rng.uniform(0.3, 1.0)
            x = np.minimum((t[sel] - start) / ramp, (start + length - t[sel]) / ramp)
            pw[sel] = 120.0 + (level - 120.0) * np.clip(x, 0.0, 1.0)
        else:
            other = rng.uniform(150.0, pw_max_us)
            pw[sel] = np.where(t[sel] < start + 0.5 * length, level, other)
        start += length + rng.uniform(*rest_s)
    return np.round(np.clip(pw, 0.0, pw_max_us))


def hamstring_protocol(rng: np.random.Generator, pw_q_us: np.ndarray, pw_max_us: float = 420.0) -> np.ndarray:
    """Hamstring bursts of 0.5-1.5 s at 150-350 us in some of the quadriceps' rests (0 elsewhere)."""
    t = np.arange(pw_q_us.size) / FS_HZ
    pw = np.zeros_like(t)
    off = np.concatenate(([False], pw_q_us == 0, [False]))
    edges = np.flatnonzero(np.diff(off.astype(int)))
    for i0, i1 in zip(edges[::2], edges[1::2]):
        if (i1 - i0) / FS_HZ > 1.2 and rng.random() < 0.6:
            length = min(rng.uniform(0.5, 1.5), (i1 - i0) / FS_HZ - 0.6)
            a = t[i0] + 0.3
            pw[(t >= a) & (t < a + length)] = rng.uniform(150.0, min(350.0, pw_max_us))
    return np.round(pw)


def draw_effect(rng: np.random.Generator, effect: str, form: str | None = None) -> dict:
    """A realistic size for one effect in one form (a random form if none is given)."""
    if effect not in CANDIDATES:
        raise ValueError(f"unknown effect {effect!r}")
    form = form or FORMS[effect][rng.integers(len(FORMS[effect]))]
    return CANDIDATES[effect].draw(rng, form)


# torques outside the vocabulary, in the kernel's term forms with parameters off the discovery's grids
# (plausible values): kind -> (form, coefficient range, parameter range, what the kind of term is)
UNMODELLED = {
    "stretch_reflex": (TERM_EXTENSION_ABOVE, (6.0, 15.0), (0.3, 0.7), "velocity"),
    "coulomb_friction": (TERM_COULOMB, (-0.6, -0.2), (0.02, 0.03), "friction"),
    "end_stop": (TERM_EXTENSION_STOP, (40.0, 120.0), (0.04, 0.1), "angle"),  # limit: rad short of the largest extension
    "activation_damping": (TERM_ACT_VELOCITY, (-4.0, -1.5), (0.0, 0.0), "activation"),
}


def draw_unmodelled(rng: np.random.Generator, kind: str) -> dict:
    """One torque outside the vocabulary (``UNMODELLED``) at a plausible size: its kind, the kernel's term
    (form, coefficient, parameter) and the kind of term that describes it."""
    if kind not in UNMODELLED:
        raise ValueError(f"unknown unmodelled torque {kind!r}; known: {', '.join(UNMODELLED)}")
    form, coef, param, term_kind = UNMODELLED[kind]
    return {"kind": kind, "form": form, "coefficient": float(rng.uniform(*coef)),
            "parameter": float(rng.uniform(*param)), "term_kind": term_kind}


def _within_reach(u: dict, nominal_deg: np.ndarray) -> dict:
    """An end stop's limit drawn short of the largest extension the nominal model reaches (else it is never met)."""
    if u["kind"] != "end_stop":
        return u
    return dict(u, parameter=math.radians(float(nominal_deg.min())) + u["parameter"])


def _term_slots(unmodelled: list[dict]) -> np.ndarray | None:
    """The kernel's term slots for the unmodelled torques (None: none)."""
    if not unmodelled:
        return None
    return np.array([[v for u in unmodelled for v in (u["form"], u["coefficient"], u["parameter"])]])


def _apply(leg: LegParams, sched, effects: list[dict], stimulated: np.ndarray | None = None):
    """The parameter array and the other kernel inputs (``TruthInputs``) that carry the effects in their
    drawn forms (``stimulated``: True at each sample with a pulse, for the effects placed in the rests).

    Fatigue and potentiation follow the activation the leg actually has: the recruitment curve as a
    recruitment shift leaves it (SPEC's fitness in the kernel does so by itself; the per-pulse forms
    here accumulate alpha from the same moved curve). A capacity shift, a delay or a passive torque
    leave alpha alone (a delay moves each pulse, and its gain with it, later)."""
    q = leg.quadriceps
    for e in effects:
        q = CANDIDATES[e["effect"]].truth_curve(q, e, leg)
    # the stimulation on the curve as the effects leave it: those are the fibres that fatigue or potentiate
    truth = TruthInputs(q, leg.hamstrings, delivered_activation_s(replace(leg, quadriceps=q), sched.pw_q_pulses_us),
                        sched.h_s, sched.pw_q_pulses_us)
    truth.stimulated = stimulated
    for e in effects:
        CANDIDATES[e["effect"]].truth(truth, e, leg)
    p = replace(leg, quadriceps=truth.q, hamstrings=truth.h,
                viscosity_nms=leg.viscosity_nms * truth.viscosity_factor).to_array(truth.fatigue)
    p[QUAD + FCM] *= truth.fcm_only
    return p, truth


def truth_size(e: dict, leg: LegParams, clean: dict) -> float:
    """The one size per effect that the benchmark compares with the diagnosis (same definition there)."""
    return CANDIDATES[e["effect"]].truth_size(e, clean)


def coloured_noise(rng: np.random.Generator, n: int, std_deg: float, tau_s: float = 1.0) -> np.ndarray:
    """Low-frequency sensor noise: a first-order autoregressive process with time constant tau_s."""
    a = math.exp(-1.0 / (tau_s * FS_HZ))
    e = rng.normal(0.0, std_deg * math.sqrt(1.0 - a * a), n)
    return signal.lfilter([1.0], [1.0, -a], e, zi=[std_deg * rng.normal() * a])[0]


def _chain(filter_kind: str):
    """The anti-noise filter as applied: forward-backward, causally (started in steady state) or not at all."""
    b, a = signal.butter(4, FILTER_HZ / (0.5 * FS_HZ))
    if filter_kind == "zero_phase":
        return lambda x: signal.filtfilt(b, a, x)
    if filter_kind == "causal":
        return lambda x: signal.lfilter(b, a, x, zi=signal.lfilter_zi(b, a) * x[0])[0]
    if filter_kind == "none":
        return lambda x: x
    raise ValueError(f"filter_kind must be zero_phase, causal or none, got {filter_kind!r}")


def make_case(rng: np.random.Generator, leg: LegParams, effects: list[dict], duration_s: float = 90.0,
              noise_deg: float | None = None, pw_q_us: np.ndarray | None = None, filter_kind: str = "zero_phase",
              hamstrings: bool = False, coloured_deg: float = 0.0, quantum_deg: float = 0.0,
              unmodelled: list[dict] | None = None) -> Case:
    """One recording of ``leg`` with ``effects`` (random protocol unless pw_q_us is given at 100 Hz;
    hamstring bursts in the quadriceps' rests if ``hamstrings``); the sensor adds white noise, low-frequency
    noise of ``coloured_deg`` (std) and rounds to ``quantum_deg`` if given. ``unmodelled``: joint torques
    outside the vocabulary (``draw_unmodelled``), carried by the kernel's terms."""
    t = np.arange(int(round(duration_s * FS_HZ)) + 1) / FS_HZ
    rests = max((CANDIDATES[e["effect"]].protocol_rest_s for e in effects), default=Effect.protocol_rest_s)
    pw_q = (random_protocol(rng, duration_s, leg.pw_max_us, rests) if pw_q_us is None
            else np.asarray(pw_q_us, float))
    pw_h = hamstring_protocol(rng, pw_q, leg.pw_max_us) if hamstrings else np.zeros_like(t)
    sched = schedule(leg, t, pw_q, pw_h, max_step_s=GEN_STEP_S)
    p, tr = _apply(leg, sched, effects, (pw_q > 0) | (pw_h > 0))
    nominal = simulate(leg, t, pw_q, pw_h).theta_deg
    unmodelled = [_within_reach(u, nominal) for u in unmodelled or []]
    theta, mu = simulate_effects(leg, sched, [{}], gains=tr.gains[None, :], delay_steps=[tr.delay_steps],
                                 torques_nm=tr.torques_nm[None, :] if tr.torques_nm.any() else None,
                                 passive=tr.passive[None, :], p=p[None, :], terms=_term_slots(unmodelled or []))
    clean = theta[0]
    sigma = rng.uniform(0.2, 0.5) if noise_deg is None else noise_deg
    chain = _chain(filter_kind)
    noise = rng.normal(0.0, sigma, t.size)
    if coloured_deg > 0:
        noise += coloured_noise(rng, t.size, coloured_deg)
    sensor = clean + sum((f(t, rng) for f in tr.sensor_deg), np.zeros(t.size))
    measured = chain(sensor + noise)
    noise_rms = float(np.std(measured - chain(sensor)))  # the filter is linear: this is the filtered noise
    for glitch in tr.glitches:
        measured = glitch(measured, rng)
    if quantum_deg > 0:
        measured = quantum_deg * np.round(measured / quantum_deg)
    cap_end = float(mu[0, -1]) * float(np.interp(t[-1], np.arange(tr.gains.size) / leg.frequency_hz, tr.gains))
    info = {"capacity_end": cap_end,
            "passive_at_max_ext_nm": float(passive_flex_torque(float(np.radians(clean.min())), leg.to_array(),
                                                               tr.passive)),
            "sensor_range_deg": float(np.ptp(sensor - clean)),
            "cum_activation_s": tr.cum_activation_s, "pulse_period_s": 1.0 / leg.frequency_hz}
    truth = {
        "subject": leg.name,
        "fcm": leg.fcm,
        "effects": [dict(e, size=truth_size(e, leg, info)) for e in effects] or [{"effect": "none", "size": 0.0}],
        "noise_sigma_deg": sigma,
        "noise_rms_deg": noise_rms,
        "coloured_noise_deg": coloured_deg,
        "quantum_deg": quantum_deg,
        "filter": filter_kind,
        "hamstrings": bool(hamstrings),
        "duration_s": duration_s,
        "capacity_end": cap_end,
        "min_angle_deg": float(clean.min()),
    }
    if unmodelled:
        truth["unmodelled"] = unmodelled
    return Case(leg, t, pw_q, pw_h, measured, clean, nominal, truth)


def write_case(case: Case, csv_path: Path, truth_path: Path) -> None:
    """The recording as SPEC 5 CSV (no hint of the truth) and the truth as JSON, in separate places."""
    write_protocol(csv_path, case.t_s, case.pw_q_us, case.pw_h_us, knee_angle_deg=np.round(case.measured_deg, 4),
                   metadata={"subject": case.leg.name, "frequency_hz": f"{case.leg.frequency_hz:g}"})
    truth_path.parent.mkdir(parents=True, exist_ok=True)
    truth_path.write_text(json_text(case.truth), encoding="utf-8")


MAX_DURATION_S = 4 * 3600.0  # a long lab session; what the diagnosis is asked to handle


def _parser():
    ap = ArgumentParser(prog="python -m fes_gym.diagnose.generator",
                        description="A recording (SPEC 5) with concealed effects; the truth goes to a separate JSON.")
    ap.add_argument("csv", type=Path)
    ap.add_argument("truth", type=Path)
    ap.add_argument("--leg", default="S6L", help="leg name or .toml file (default S6L)")
    ap.add_argument("--effect", action="append", default=[], help="effect or effect:form (repeat for a pair)")
    # a recording the diagnosis would refuse is no test of it (and too short to low-pass)
    ap.add_argument("--duration", type=finite_float(MIN_RECORDING_S, MAX_DURATION_S), default=90.0,
                    help=f"seconds, in [{MIN_RECORDING_S:g}, {MAX_DURATION_S:g}] (default 90)")
    ap.add_argument("--filter", default="zero_phase", choices=("zero_phase", "causal", "none"))
    ap.add_argument("--hamstrings", action="store_true")
    ap.add_argument("--coloured-noise", type=finite_float(0.0, 10.0), default=0.0,
                    help="std (deg) of low-frequency sensor noise, 0-10")
    ap.add_argument("--quantum", type=finite_float(0.0, 10.0), default=0.0,
                    help="the sensor's resolution (deg), 0-10: angles rounded to it")
    ap.add_argument("--seed", type=int_in(0), default=0, help="a whole number >= 0 (default 0)")
    return ap


def _main(argv: list[str] | None = None) -> int:
    from fes_gym.subjects import load_subject

    ap = _parser()
    args = ap.parse_args(argv)
    leg = load_subject(args.leg)
    rng = np.random.default_rng(args.seed)
    effects = []
    for spec in args.effect:
        name, _, form = spec.partition(":")
        if name not in FORMS or (form and form not in FORMS[name]):
            known = ", ".join(f"{k}:{'|'.join(v)}" for k, v in FORMS.items())
            ap.error(f"unknown effect/form {spec!r}; known: {known}")
        if any(e["effect"] == name for e in effects):  # drawn twice, applied twice, one truth size for both
            ap.error(f"--effect {spec}: {name} given twice; a pair is two different effects")
        effects.append(draw_effect(rng, name, form or None))
    with Outputs(inputs=[args.leg if args.leg.endswith(".toml") else None]) as outputs:
        csv_tmp, truth_tmp = outputs.file(args.csv, "csv"), outputs.file(args.truth, "truth")
        case = make_case(rng, leg, effects, args.duration, filter_kind=args.filter,
                         hamstrings=args.hamstrings or any(CANDIDATES[e["effect"]].needs_hamstrings for e in effects),
                         coloured_deg=args.coloured_noise, quantum_deg=args.quantum)
        write_case(case, csv_tmp, truth_tmp)
    print(f"wrote {args.csv} and {args.truth}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """python -m fes_gym.diagnose.generator OUT.csv TRUTH.json [--leg S6L] [--effect E[:FORM]]... [--seed N]"""
    return run(_main, argv, prog="python -m fes_gym.diagnose.generator")


if __name__ == "__main__":
    raise SystemExit(main())
