"""python -m lab.diagnose.benchmark [--quick] [--seed-base N] — the diagnosis on recordings with
concealed effects.

Part 0: 44 cases (30 single effects, 5 per effect in every generator form; 6 without effect; 8 pairs) on
all five legs, 90 s recordings and some of 30 s (one per effect, two of the none cases, two pairs), with
the anti-noise filter applied forward-backward, causally or not at all, some with hamstring bursts; part 1
the measurement layer, joint damping and the hamstrings; part 2 torques outside the vocabulary; part 3
pairs with a small second effect; parts 4 on the effects added since, each in its own part (see ``plan``).
Each is written as SPEC 5 CSV, read back and diagnosed on one thread; the truth stays in the
generator's JSON. Writes results/diagnosis/benchmark.md and .json for the default seed base (1000),
benchmark_seed<N>.md and .json for another.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from fes_gym.cli.common import ArgumentParser, Outputs, int_in, run
from fes_gym.diagnose.core import diagnose
from fes_gym.diagnose.discover import term_label
from fes_gym.diagnose.effects import CANDIDATES
from fes_gym.diagnose.figures import benchmark_figure
from fes_gym.diagnose.generator import FORMS, UNMODELLED, draw_effect, draw_unmodelled, make_case, write_case
from fes_gym.io import read_protocol
from fes_gym.subjects import SUBJECTS, load_subject

OUT = Path("results/diagnosis")
PAIRS = [("force_capacity_shift", "fatigue"), ("fatigue", "electromechanical_delay"),
         ("recruitment_shift", "passive_stiffness"), ("potentiation", "electromechanical_delay"),
         ("force_capacity_shift", "passive_stiffness"), ("fatigue", "passive_stiffness"),
         ("recruitment_shift", "fatigue"), ("force_capacity_shift", "electromechanical_delay")]
SIZE_UNIT = {name: e.size_unit for name, e in CANDIDATES.items()}
# part 3: pairs whose second effect is small, a passive torque toward full extension of 0.2-0.25 N m at 60 deg
# from rest (plausible values) on top of a fatigue or a potentiation in any of their forms
SMALL_SECOND = {"effect": "passive_stiffness", "form": "exponential", "torque_at_60deg_nm": (0.2, 0.25)}
SMALL_FIRSTS = ("fatigue", "potentiation")


# the parts of the effects added after part 3 (each effect's ``benchmark_part``)
LATER_PARTS = sorted({e.benchmark_part for e in CANDIDATES.values()} - {0, 1, 2, 3, None})
SENSOR_NOISE = [{"coloured_deg": 0.4}, {"coloured_deg": 0.8}, {"quantum_deg": 0.1}, {"quantum_deg": 0.25},
                {"coloured_deg": 0.5, "quantum_deg": 0.1}]  # a nominal leg through a noisy sensor: no physics


def plan(quick: bool = False, seed_base: int = 1000) -> list[dict]:
    """The case list: effect(s), form(s), leg, duration, seed. Part 0 (its seeds fixed since it was first
    drawn): 5 cases of each part-0 effect, 6 without effect, 8 pairs. Part 1 (the measurement layer,
    joint damping, the hamstrings): 5 cases of each part-1 effect in turn through its forms, then a
    nominal leg through coloured or quantised sensor noise (``SENSOR_NOISE``). Part 2: 5 cases of each
    torque outside the vocabulary (``generator.UNMODELLED``). Part 3: 10 pairs whose second effect is small
    (``SMALL_SECOND``). Parts 4 on (``LATER_PARTS``): 5 cases of each later effect in turn through its forms, in
    the order of their parts, so that every earlier case keeps its seed."""
    cases = _part0()
    for i, (name, effect) in enumerate((n, e) for n, e in CANDIDATES.items() if e.benchmark_part == 1):
        for k in range(5):
            cases.append({"effects": [(name, effect.forms[k % len(effect.forms)])], "leg": SUBJECTS[(i + k) % 5],
                          "duration_s": 30.0 if k == 2 else 90.0, "part": 1, "hamstrings": effect.needs_hamstrings})
    for k, sensor in enumerate(SENSOR_NOISE):
        cases.append({"effects": [], "leg": SUBJECTS[k % 5], "duration_s": 90.0, "part": 1, "sensor": sensor})
    for i, kind in enumerate(UNMODELLED):  # part 2: a torque outside the vocabulary, 5 cases of each
        for k in range(5):
            cases.append({"effects": [], "unmodelled": kind, "leg": SUBJECTS[(i + k) % 5], "duration_s": 90.0,
                          "part": 2})
    for k in range(10):  # part 3: pairs with a small second effect
        cases.append({"effects": [(SMALL_FIRSTS[k % 2], None), (SMALL_SECOND["effect"], SMALL_SECOND["form"])],
                      "small": SMALL_SECOND, "leg": SUBJECTS[k % 5], "duration_s": 90.0, "part": 3})
    later = sorted((e.benchmark_part, n) for n, e in CANDIDATES.items() if e.benchmark_part in LATER_PARTS)
    for i, (part, name) in enumerate(later):
        effect = CANDIDATES[name]
        for k in range(5):
            cases.append({"effects": [(name, effect.forms[k % len(effect.forms)])], "leg": SUBJECTS[(i + k) % 5],
                          "duration_s": 30.0 if k == 2 else 90.0, "part": part, "hamstrings": effect.needs_hamstrings})
    for n, c in enumerate(cases):
        c["seed"] = seed_base + n
        # the measurement chain varies too: every 4th recording filtered causally, every 7th unfiltered;
        # every 3rd also stimulates the hamstrings
        c["filter"] = "causal" if n % 4 == 1 else "none" if n % 7 == 3 else "zero_phase"
        c["hamstrings"] = c.get("hamstrings", False) or n % 3 == 2
    return cases[::6] if quick else cases


def _part0() -> list[dict]:
    cases = []
    for i, effect in enumerate(n for n, e in CANDIDATES.items() if e.benchmark_part == 0):
        for k in range(5):
            cases.append({"effects": [(effect, FORMS[effect][k % len(FORMS[effect])])],
                          "leg": SUBJECTS[(i + k) % 5], "duration_s": 30.0 if k == 2 else 90.0})
    for k in range(6):
        cases.append({"effects": [], "leg": SUBJECTS[k % 5], "duration_s": 30.0 if k in (2, 4) else 90.0})
    for k, pair in enumerate(PAIRS):
        cases.append({"effects": [(e, None) for e in pair], "leg": SUBJECTS[(k + 2) % 5],
                      "duration_s": 30.0 if k in (1, 4) else 90.0})
    return cases


def fitted_size(effect: str, dj: dict, min_angle_deg: float, leg) -> float:
    """The diagnosis' size of ``effect``, in the unit of the generator's truth."""
    p = next(e["parameters"] for e in dj["effects"] if _internal(e) == effect)
    return CANDIDATES[effect].fitted_size(p, min_angle_deg, leg)


def _internal(entry: dict) -> str:
    """The registry's name of a reported effect (a hamstrings' capacity change is reported as the hamstrings')."""
    return next((n for n, e in CANDIDATES.items() if e.effect == entry["effect"]
                 and (e.needs_hamstrings == (entry.get("muscle") == "hamstrings"))), entry["effect"])


def _drawn(rng: np.random.Generator, effect: str, form: str | None, small: dict) -> dict:
    """One effect as the generator draws it; for the small second effect of part 3, its size from ``small``'s range."""
    e = draw_effect(rng, effect, form)
    if small.get("effect") == effect:
        e |= {k: float(rng.uniform(*v)) for k, v in small.items() if isinstance(v, tuple)}
    return e


def run_case(spec: dict, work: Path) -> dict:
    rng = np.random.default_rng(spec["seed"])
    leg = load_subject(spec["leg"])
    effects = [_drawn(rng, e, f, spec.get("small", {})) for e, f in spec["effects"]]
    unmodelled = [draw_unmodelled(rng, spec["unmodelled"])] if spec.get("unmodelled") else []
    case = make_case(rng, leg, effects, spec["duration_s"], filter_kind=spec["filter"], hamstrings=spec["hamstrings"],
                     unmodelled=unmodelled, **spec.get("sensor", {}))
    csv = work / f"case_{spec['seed']}.csv"
    write_case(case, csv, work / "truth" / f"case_{spec['seed']}.json")
    rec = read_protocol(csv)  # the diagnosis sees the file only
    t0 = time.process_time()  # CPU time of this one-thread process: what other jobs on the machine do not change
    d = diagnose(leg, rec.t_s, rec.pw_q_us, rec.pw_h_us, rec.knee_angle_deg)
    elapsed = time.process_time() - t0
    dj = d.to_json()
    truth = case.truth
    true_set = [e["effect"] for e in truth["effects"]]
    found = [_internal(e) for e in dj["effects"] if e["effect"] != "none"]
    sizes = []
    for e in truth["effects"]:
        if e["effect"] in found:
            fs = fitted_size(e["effect"], dj, float(np.min(rec.knee_angle_deg)), leg)
            sizes.append({"effect": e["effect"], "form": e["form"], "true": e["size"], "fitted": fs,
                          "rel_err": abs(fs - e["size"]) / max(abs(e["size"]), 1e-9)})
    noise_rms = truth["noise_rms_deg"]
    gap = np.abs(case.clean_deg - case.nominal_deg)
    inside = np.zeros(gap.size, bool)
    for a, b in dj["windows"]:
        inside |= (rec.t_s >= a - 1e-9) & (rec.t_s <= b + 1e-9)
    acts = gap > 3.0 * noise_rms
    return {
        "seed": spec["seed"], "leg": spec["leg"], "duration_s": spec["duration_s"], "filter": spec["filter"],
        "hamstrings": spec["hamstrings"], "filter_found": dj["fit"]["measurement_filter"],
        "truth": true_set, "forms": [e.get("form", "") for e in truth["effects"]],
        "part": spec.get("part", 0), "sensor": spec.get("sensor", {}),
        "effect": _internal(dj["effects"][0]), "found": found, "unexplained": dj["unexplained"], "sizes": sizes,
        "ambiguous_with": dj["ambiguous_with"], "selection": d.selection.to_json(),
        "fit": dj["fit"], "true_noise_rms_deg": noise_rms, "elapsed_s": elapsed,
        "window_coverage": float(inside[acts].mean()) if acts.any() else None,
        "window_precision": float((gap[inside] > noise_rms).mean()) if inside.any() else None,
        **({"unmodelled": truth["unmodelled"], "discovered": dj.get("discovered")} if unmodelled else {}),
    }


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


@dataclass(frozen=True)
class Finding:
    """One judged measure of the benchmark: its name, the value measured (as shown), the target, and
    whether it holds (None where there is no target)."""

    name: str
    measured: str
    target: str = ""
    holds: bool | None = None


def _share(name: str, hits: list[bool], target: float | None, target_text: str) -> Finding:
    """A share of cases with a count; holds when at least ``target``."""
    if not hits:
        return Finding(name, "no cases", target_text)
    share = float(np.mean(hits))
    return Finding(name, f"{_pct(share)} ({sum(hits)}/{len(hits)})", target_text,
                   None if target is None else share >= target - 1e-12)


def findings(rows: list[dict]) -> list[Finding]:
    """The benchmark's summary, judged against its targets: part 0 as first drawn, then part 1."""
    part = [[r for r in rows if r.get("part", 0) == k] for k in (0, 1, 2, 3)]
    return (_findings0(part[0]) + _findings1(part[1]) + _findings2(part[2]) + _findings3(part[3], rows)
            + _findings_later([r for r in rows if r.get("part", 0) in LATER_PARTS]))


def _findings_later(rows: list[dict]) -> list[Finding]:
    """The effects added after part 3: each found, and its size."""
    out = []
    for name in dict.fromkeys(r["truth"][0] for r in rows):
        mine = [r for r in rows if r["truth"] == [name]]
        out.append(_share(f"part {mine[0]['part']}: {name} found", [name in r["found"] for r in mine], 0.8,
                          ">= 80 %"))
        out.append(_share(f"part {mine[0]['part']}: {name} sizes within 20 % of truth",
                          [s["rel_err"] <= 0.2 for r in mine for s in r["sizes"]], None, ""))
    return out


def _findings3(rows: list[dict], every: list[dict]) -> list[Finding]:
    """Single-effect cases of every part answered with two effects (measurement effects included), and the pairs
    with a small second effect found."""
    single = [r for r in every if len(r["truth"]) == 1 and r["truth"] != ["none"] and not r.get("unmodelled")]
    out = []
    if single:
        false = [len(r["found"]) >= 2 for r in single]
        out.append(Finding("single-effect cases answered with a pair (false pairs)",
                           f"{_pct(np.mean(false))} ({sum(false)}/{len(false)})", "<= 5 %", np.mean(false) <= 0.05))
    if rows:
        out.append(_share("part 3: pairs with a small second effect (passive 0.2-0.25 N m), both found",
                          [set(r["truth"]) <= set(r["found"]) for r in rows], 0.9, ">= 90 %"))
    return out


def _discovered_ratio(r: dict) -> float:
    """The discovered model's held-out NRMSD over the noise floor there (inf when nothing was discovered)."""
    d = r.get("discovered")
    return d["heldout_nrmsd_pct"] / r["fit"]["heldout_noise_floor_nrmsd_pct"] if d else float("inf")


def _findings2(rows: list[dict]) -> list[Finding]:
    """Torques outside the vocabulary: flagged, and their form discovered."""
    if not rows:
        return []
    t90 = [r["discovered"]["elapsed_s"] for r in rows if r.get("discovered") and r["duration_s"] == 90.0]
    ratio = np.array([_discovered_ratio(r) for r in rows])
    return [
        _share("part 2: a torque outside the vocabulary flagged unexplained", [r["unexplained"] for r in rows], 1.0,
               "all"),
        _share("part 2: discovered model's held-out NRMSD within 1.5x the noise floor", list(ratio <= 1.5), 0.8,
               ">= 80 %"),
        _share("part 2: the right kind of term (velocity, angle, friction, activation) first",
               [bool(r.get("discovered")) and r["discovered"]["kinds"][0] == r["unmodelled"][0]["term_kind"]
                for r in rows], 0.8, ">= 80 %"),
        Finding("part 2: discovered held-out NRMSD / noise floor: median, max",
                f"{np.median(ratio):.2f}, {np.max(ratio):.2f}"),
        Finding("part 2: CPU time the discovery adds per 90 s recording: median, max",
                f"{np.median(t90):.1f} s, {np.max(t90):.1f} s" if t90 else "none", "<= 15 s",
                bool(t90) and max(t90) <= 15.0),
    ]


def _findings1(rows: list[dict]) -> list[Finding]:
    """The measurement layer, joint damping and the hamstrings (SPEC §6)."""
    if not rows:
        return []
    physics = {n for n, e in CANDIDATES.items() if e.kind == "physics"}
    faulty = [r for r in rows if not set(r["truth"]) & physics]  # a nominal leg through a faulty sensor
    named = [r for r in faulty if r["truth"] != ["none"]]
    ham = [r for r in rows if r["truth"] == ["hamstrings_capacity_shift"]]
    damp = [r for r in rows if r["truth"] == ["joint_damping"]]
    sizes = [s for r in rows for s in r["sizes"]]
    return [
        _share("part 1: nominal leg through a faulty sensor, no physics named",
               [not set(r["found"]) & physics for r in faulty], 0.9, "all but 1 in 10"),
        _share("part 1: the sensor fault named (offset, drift, outliers)",
               [set(r["truth"]) <= set(r["found"]) for r in named], 1.0, "all"),
        _share("part 1: a hamstrings' capacity change named as the hamstrings'",
               [r["effect"] == "hamstrings_capacity_shift" for r in ham], 1.0, "all"),
        _share("part 1: a joint damping change named joint_damping", [r["effect"] == "joint_damping" for r in damp],
               1.0, "all"),
        _share("part 1: fitted sizes within 20 % of truth", [s["rel_err"] <= 0.2 for s in sizes], None, ""),
    ]


def _findings0(rows: list[dict]) -> list[Finding]:
    """The part first drawn: single effects, none, pairs, sizes, fit, windows, time."""
    if not rows:
        return []
    single = [r for r in rows if len(r["truth"]) == 1 and r["truth"][0] != "none"]
    none = [r for r in rows if r["truth"] == ["none"]]
    pairs = [r for r in rows if len(r["truth"]) == 2]
    sizes = [s for r in rows for s in r["sizes"]]
    eff_rows = [r for r in rows if r["truth"] != ["none"]]
    ratio = np.array([r["fit"]["heldout_corrected_nrmsd_pct"] / r["fit"]["heldout_noise_floor_nrmsd_pct"]
                      for r in rows])
    cov = [r["window_coverage"] for r in eff_rows if r["window_coverage"] is not None]
    prec = [r["window_precision"] for r in eff_rows if r["window_precision"] is not None]
    quiet = sum(r["window_precision"] is None for r in none)
    t90 = [r["elapsed_s"] for r in rows if r["duration_s"] == 90.0]
    t30 = [r["elapsed_s"] for r in rows if r["duration_s"] == 30.0]
    out = [
        _share("single effects named correctly", [r["effect"] == r["truth"][0] for r in single], 0.95, ">= 95 %"),
        _share("`none` cases answered `none`", [r["effect"] == "none" for r in none], 1.0, "100 %"),
        _share("pairs: both effects found", [set(r["truth"]) <= set(r["found"]) for r in pairs], 0.8, ">= 80 %"),
        _share("pairs: `effect` is one of the two", [r["effect"] in r["truth"] for r in pairs], None, ""),
        _share("fitted sizes within 20 % of truth", [s["rel_err"] <= 0.2 for s in sizes], 1.0, "all"),
        Finding("held-out corrected NRMSD / noise floor: median, max", f"{np.median(ratio):.2f}, {np.max(ratio):.2f}",
                "<= 1.5", bool(np.max(ratio) <= 1.5)),
        Finding("cases with that ratio <= 1.5", _pct(np.mean(ratio <= 1.5))),
        Finding("windows cover where the effect acts (median, min)", f"{_pct(np.median(cov))}, {_pct(np.min(cov))}"),
        Finding("window time where the effect moves the angle by more than the noise RMS (median, min)",
                f"{_pct(np.median(prec))}, {_pct(np.min(prec))}"),
        Finding("`none` recordings without any window", f"{quiet}/{len(none)}", "all", quiet == len(none)),
        Finding("answers flagged as not separable from another effect",
                f"{sum(bool(r.get('ambiguous_with')) for r in rows)}/{len(rows)}"),
        Finding("measurement filter read from the noise (zero_phase / causal / none)",
                _pct(np.mean([r["filter"] == r["filter_found"] for r in rows]))),
        Finding("CPU time per 90 s recording: median, max", f"{np.median(t90):.1f} s, {np.max(t90):.1f} s", "<= 15 s",
                bool(np.max(t90) <= 15.0)),
    ]
    if t30:
        out.append(Finding("CPU time per 30 s recording: median, max", f"{np.median(t30):.1f} s, {np.max(t30):.1f} s"))
    return out


def _holds(f: Finding) -> str:
    return "" if f.holds is None else "yes" if f.holds else "**no**"


def _case_line(r: dict, short: dict[str, str]) -> str:
    f = r["fit"]
    truth = ", ".join(f"{short[t]} ({fm})" if fm else short[t] for t, fm in zip(r["truth"], r["forms"]))
    truth += "".join(f", {k.removesuffix('_deg')} {v:g} deg" for k, v in r.get("sensor", {}).items())
    sz = "; ".join(f"{short[s['effect']]} {s['true']:.3g} -> {s['fitted']:.3g}" for s in r["sizes"])
    cov_s = "" if r["window_coverage"] is None else _pct(r["window_coverage"])
    chain = r["filter"] if r["filter"] == r["filter_found"] else f"{r['filter']} ({r['filter_found']})"
    return (f"| {r['seed']} | {r['leg']} | {r['duration_s']:.0f} | {chain} | {'yes' if r['hamstrings'] else ''} | "
            f"{truth} | {short[r['effect']]} | {', '.join(short[x] for x in r['found']) or 'none'} | "
            f"{'yes' if r['unexplained'] else 'no'} | "
            f"{f['heldout_nominal_nrmsd_pct']:.2f} -> {f['heldout_corrected_nrmsd_pct']:.2f} | "
            f"{f['heldout_noise_floor_nrmsd_pct']:.2f} | {sz} | {cov_s} | {r['elapsed_s']:.1f} |")


def _discovered_lines(rows: list[dict]) -> list[str]:
    """Part 2's table: each torque outside the vocabulary, the form discovered, and how it predicts."""
    if not rows:
        return []
    lines = ["", "## Torques outside the vocabulary: truth and discovered form", "",
             "| seed | leg | truth (N m, toward flexion) | discovered | on effects | held-out NRMSD vocabulary -> "
             "discovered (%) | noise floor (%) | discovery CPU (s) |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        truth = " ".join(f"{u['coefficient']:+.3g} * {term_label(u['form'], u['parameter'])}" for u in r["unmodelled"])
        d = r.get("discovered")
        found = d["formula"].removeprefix("tau_nm = ") if d else "nothing"
        on = (", ".join(d["with_effects"]) or "none") if d else ""
        after = f"{d['heldout_nrmsd_pct']:.2f}" if d else "-"
        lines.append(f"| {r['seed']} | {r['leg']} | {r['unmodelled'][0]['kind']}: {truth} | {found} | {on} | "
                     f"{r['fit']['heldout_corrected_nrmsd_pct']:.2f} -> {after} | "
                     f"{r['fit']['heldout_noise_floor_nrmsd_pct']:.2f} | {d['elapsed_s'] if d else 0:.1f} |")
    return lines


def markdown(rows: list[dict], found: list[Finding], command: str, figure: str = "") -> str:
    """The benchmark's page, rendered from its rows and findings."""
    labels = ["none", *CANDIDATES]
    short = {"none": "none"} | {name: e.short for name, e in CANDIDATES.items()}
    lines = [
        "# Diagnosis benchmark (concealed effects)", "",
        f"Made by `{command}` (one numba thread; CPU time per case in the table, which other jobs on the "
        "machine do not change). Recordings from "
        "`fes_gym.diagnose.generator`: random quadriceps pulse trains (150-420 us), all five legs, "
        "sensor noise 0.2-0.5 deg, 100 Hz, 4th-order 30 Hz Butterworth (forward-backward; every 4th "
        "recording causal, every 7th unfiltered), every 3rd with hamstring bursts in the quadriceps' rests; "
        "effects in the candidates' forms and in other forms (see each effect's `forms`). The diagnosis "
        "reads only the CSV. Part 0 is the benchmark as first drawn (its seeds unchanged); part 1 adds the "
        "measurement effects (sensor offset, drift, outliers), joint damping and the hamstrings' capacity, and "
        "a nominal leg seen through coloured (low-frequency, AR(1) with a 1 s time constant) or quantised "
        "sensor noise; part 2 adds joint torques outside the vocabulary; part 3 pairs whose second effect is small "
        "(a passive torque toward full extension of 0.2-0.25 N m at 60 deg from rest on top of a fatigue or a "
        "potentiation); parts 4 on each add one effect added since, 5 cases through its forms. Every row keeps the "
        "evidence its answer weighed (`selection`), which "
        "`python -m lab.diagnose.calibration` reads.", "",
        "## Summary", "",
        "| measure | result | target | holds |", "|---|---|---|---|",
        *[f"| {f.name} | {f.measured} | {f.target} | {_holds(f)} |" for f in found], "",
        "Window coverage: share of the samples where the effect moves the clean angle by more than 3x "
        "the recorded noise RMS that fall inside a located window.", "",
        *([f"![answers and sizes against the truth]({figure})", ""] if figure else []),
        "## Confusion matrix (single effects and `none`; rows: truth, columns: `effect` answered)", "",
        "| truth \\ answer | " + " | ".join(short[x] for x in labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    singles = [r for r in rows if len(r["truth"]) == 1 and not r.get("unmodelled")]
    for t in labels:
        rs = [r for r in singles if r["truth"][0] == t]
        lines.append(f"| {short[t]} | " + " | ".join(str(sum(r["effect"] == a for r in rs)) for a in labels) + " |")
    lines += ["", "## Cases", "",
              "| seed | leg | s | filter (read) | hams | truth (form) | answer | effects found | unexpl. | "
              "nominal -> corrected held-out NRMSD (%) | noise floor (%) | sizes true -> fitted | windows cover | "
              "time (s) |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [_case_line(r, short) for r in rows]
    lines += _discovered_lines([r for r in rows if r.get("unmodelled")])
    lines += ["", "## Recovered vs true sizes", "", "| effect | form | unit | true | fitted | error |",
              "|---|---|---|---|---|---|"]
    for s in sorted((s for r in rows for s in r["sizes"]), key=lambda s: s["effect"]):
        lines.append(f"| {s['effect']} | {s['form']} | {SIZE_UNIT[s['effect']]} | {s['true']:.3g} | {s['fitted']:.3g} "
                     f"| {_pct(s['rel_err'])} |")
    return "\n".join(lines) + "\n"


def _main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="python -m lab.diagnose.benchmark")
    ap.add_argument("--quick", action="store_true", help="every 6th case only")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--seed-base", type=int_in(0), default=1000, help="seed of the first case (others follow)")
    ap.add_argument("--part", type=int, choices=(0, 1, 2, 3, *LATER_PARTS),
                    help="only this part's cases (seeds as in the whole)")
    args = ap.parse_args(argv)
    # each draw keeps its own files: benchmark.* for the default seed base, benchmark_seed<N>.* for others
    stem = "benchmark" if args.seed_base == 1000 else f"benchmark_seed{args.seed_base}"
    stem += ("_quick" if args.quick else "") + (f"_part{args.part}" if args.part is not None else "")
    specs = [c for c in plan(args.quick, args.seed_base) if args.part in (None, c.get("part", 0))]
    figured = any(not c.get("unmodelled") for c in specs)  # the figure: the vocabulary's confusion matrix and sizes
    with Outputs() as outputs:
        outputs.folder(args.out, "--out")
        exts = ("json", "png", "md") if figured else ("json", "md")
        paths = {ext: outputs.file(args.out / f"{stem}.{ext}", "--out") for ext in exts}
        numba.set_num_threads(1)  # the target is per core
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for spec in specs:
                row = run_case(spec, Path(tmp))
                rows.append(row)
                print(f"{row['seed']} {row['leg']} {row['truth']} -> {row['found']} unexplained={row['unexplained']} "
                      f"{row['elapsed_s']:.1f}s", flush=True)
        paths["json"].write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
        command = "python -m lab.diagnose.benchmark" + (" --quick" if args.quick else "") + (
            f" --seed-base {args.seed_base}" if args.seed_base != 1000 else "") + (
            f" --part {args.part}" if args.part is not None else "")
        if figured:
            benchmark_figure([r for r in rows if not r.get("unmodelled")], ["none", *CANDIDATES], SIZE_UNIT,
                             paths["png"])
        figure = f"{stem}.png" if figured else ""
        paths["md"].write_text(markdown(rows, findings(rows), command, figure), encoding="utf-8")
    print(f"wrote {args.out / (stem + '.md')}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(_main, argv, prog="python -m lab.diagnose.benchmark")


if __name__ == "__main__":
    raise SystemExit(main())
