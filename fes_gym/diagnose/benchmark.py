"""python -m fes_gym.diagnose.benchmark [--quick] [--seed-base N] — the diagnosis on recordings with
concealed effects.

44 cases (30 single effects, 5 per effect in every generator form; 6 without effect; 8 pairs) on all
five legs, 90 s recordings and some of 30 s (one per effect, two of the none cases, two pairs), with
the anti-noise filter applied forward-backward, causally or not at all, some with hamstring bursts.
Each is written as SPEC 5 CSV, read back and diagnosed on one thread; the truth stays in the
generator's JSON. Writes results/diagnosis/benchmark.md and .json for the default seed base (1000),
benchmark_seed<N>.md and .json for another.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from fes_gym.diagnose._kernels import PASSIVE_MIX, passive_flex_torque
from fes_gym.diagnose.core import diagnose
from fes_gym.diagnose.generator import FORMS, draw_effect, make_case, write_case
from fes_gym.diagnose.models import CANDIDATES
from fes_gym.io import read_protocol
from fes_gym.subjects import SUBJECTS, load_subject

OUT = Path("results/diagnosis")
PAIRS = [("force_capacity_shift", "fatigue"), ("fatigue", "electromechanical_delay"),
         ("recruitment_shift", "passive_stiffness"), ("potentiation", "electromechanical_delay"),
         ("force_capacity_shift", "passive_stiffness"), ("fatigue", "passive_stiffness"),
         ("recruitment_shift", "fatigue"), ("force_capacity_shift", "electromechanical_delay")]
SIZE_UNIT = {"force_capacity_shift": "Fcm factor", "recruitment_shift": "threshold shift (us)",
             "fatigue": "capacity lost by the end (%)", "potentiation": "capacity gained by the end (%)",
             "electromechanical_delay": "delay (ms)", "passive_stiffness": "passive torque at max extension (N m)"}


def plan(quick: bool = False, seed_base: int = 1000) -> list[dict]:
    """The case list: effect(s), form(s), leg, duration, seed."""
    cases = []
    i = 0
    for effect in CANDIDATES:
        for k in range(5):
            cases.append({"effects": [(effect, FORMS[effect][k % len(FORMS[effect])])],
                          "leg": SUBJECTS[(i + k) % 5], "duration_s": 30.0 if k == 2 else 90.0})
        i += 1
    for k in range(6):
        cases.append({"effects": [], "leg": SUBJECTS[k % 5], "duration_s": 30.0 if k in (2, 4) else 90.0})
    for k, pair in enumerate(PAIRS):
        cases.append({"effects": [(e, None) for e in pair], "leg": SUBJECTS[(k + 2) % 5],
                      "duration_s": 30.0 if k in (1, 4) else 90.0})
    for n, c in enumerate(cases):
        c["seed"] = seed_base + n
        # the measurement chain varies too: every 4th recording filtered causally, every 7th unfiltered;
        # every 3rd also stimulates the hamstrings
        c["filter"] = "causal" if n % 4 == 1 else "none" if n % 7 == 3 else "zero_phase"
        c["hamstrings"] = n % 3 == 2
    return cases[::6] if quick else cases


def fitted_size(effect: str, dj: dict, min_angle_deg: float, leg) -> float:
    p = next(e["parameters"] for e in dj["effects"] if e["effect"] == effect)
    if effect == "force_capacity_shift":
        return p["fcm_factor"]
    if effect == "recruitment_shift":
        return p["threshold_shift_us"]
    if effect in ("fatigue", "potentiation"):
        return abs(p["capacity_end_pct"] - 100.0)
    if effect == "electromechanical_delay":
        return p["delay_ms"]
    pas = np.array([PASSIVE_MIX, p["torque_at_60deg_nm"], p["width_rad"], p.get("shape", 0.0)])
    return float(passive_flex_torque(math.radians(min_angle_deg), leg.to_array(), pas))


def run_case(spec: dict, work: Path) -> dict:
    rng = np.random.default_rng(spec["seed"])
    leg = load_subject(spec["leg"])
    effects = [draw_effect(rng, e, f) for e, f in spec["effects"]]
    case = make_case(rng, leg, effects, spec["duration_s"], filter_kind=spec["filter"], hamstrings=spec["hamstrings"])
    csv = work / f"case_{spec['seed']}.csv"
    write_case(case, csv, work / "truth" / f"case_{spec['seed']}.json")
    rec = read_protocol(csv)  # the diagnosis sees the file only
    t0 = time.perf_counter()
    d = diagnose(leg, rec.t_s, rec.pw_q_us, rec.pw_h_us, rec.knee_angle_deg)
    elapsed = time.perf_counter() - t0
    dj = d.to_json()
    truth = case.truth
    true_set = [e["effect"] for e in truth["effects"]]
    found = [e["effect"] for e in dj["effects"] if e["effect"] != "none"]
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
        "effect": dj["effect"], "found": found, "unexplained": dj["unexplained"], "sizes": sizes,
        "ambiguous_with": dj["ambiguous_with"],
        "fit": dj["fit"], "true_noise_rms_deg": noise_rms, "elapsed_s": elapsed,
        "window_coverage": float(inside[acts].mean()) if acts.any() else None,
        "window_precision": float((gap[inside] > noise_rms).mean()) if inside.any() else None,
    }


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def report(rows: list[dict], command: str = "python -m fes_gym.diagnose.benchmark") -> str:
    single = [r for r in rows if len(r["truth"]) == 1 and r["truth"][0] != "none"]
    none = [r for r in rows if r["truth"] == ["none"]]
    pairs = [r for r in rows if len(r["truth"]) == 2]
    labels = ["none", *CANDIDATES]
    short = {"none": "none", "force_capacity_shift": "shift", "recruitment_shift": "recruit", "fatigue": "fatigue",
             "potentiation": "potent", "electromechanical_delay": "delay", "passive_stiffness": "passive"}
    acc = np.mean([r["effect"] == r["truth"][0] for r in single]) if single else float("nan")
    none_ok = np.mean([r["effect"] == "none" for r in none]) if none else float("nan")
    pair_ok = np.mean([set(r["truth"]) <= set(r["found"]) for r in pairs]) if pairs else float("nan")
    pair_top = np.mean([r["effect"] in r["truth"] for r in pairs]) if pairs else float("nan")
    sizes = [s for r in rows for s in r["sizes"]]
    within = np.mean([s["rel_err"] <= 0.2 for s in sizes]) if sizes else float("nan")
    eff_rows = [r for r in rows if r["truth"] != ["none"]]
    ratio = [r["fit"]["heldout_corrected_nrmsd_pct"] / r["fit"]["heldout_noise_floor_nrmsd_pct"] for r in rows]
    cov = [r["window_coverage"] for r in eff_rows if r["window_coverage"] is not None]
    prec = [r["window_precision"] for r in eff_rows if r["window_precision"] is not None]
    quiet = sum(r["window_precision"] is None for r in none)
    t90 = [r["elapsed_s"] for r in rows if r["duration_s"] == 90.0]
    t30 = [r["elapsed_s"] for r in rows if r["duration_s"] == 30.0]
    lines = [
        "# Diagnosis benchmark (concealed effects)", "",
        f"Made by `{command}` (one numba thread; wall time per case in the table). Recordings from "
        "`fes_gym.diagnose.generator`: random quadriceps pulse trains (150-420 us), all five legs, "
        "sensor noise 0.2-0.5 deg, 100 Hz, 4th-order 30 Hz Butterworth (forward-backward; every 4th "
        "recording causal, every 7th unfiltered), every 3rd with hamstring bursts in the quadriceps' rests; "
        "effects in the candidates' forms and in other forms (see `FORMS` there). The diagnosis reads only "
        "the CSV.", "",
        "## Summary", "",
        "| measure | result | target |", "|---|---|---|",
        f"| single effects named correctly | {_pct(acc)} ({sum(r['effect'] == r['truth'][0] for r in single)}/{len(single)}) | >= 95 % |",
        f"| `none` cases answered `none` | {_pct(none_ok)} ({sum(r['effect'] == 'none' for r in none)}/{len(none)}) | 100 % |",
        f"| pairs: both effects found | {_pct(pair_ok)} ({sum(set(r['truth']) <= set(r['found']) for r in pairs)}/{len(pairs)}) | >= 80 % |",
        f"| pairs: `effect` is one of the two | {_pct(pair_top)} | |",
        f"| fitted sizes within 20 % of truth | {_pct(within)} ({sum(s['rel_err'] <= 0.2 for s in sizes)}/{len(sizes)}) | all |",
        f"| held-out corrected NRMSD / noise floor: median, max | {np.median(ratio):.2f}, {np.max(ratio):.2f} | <= 1.5 |",
        f"| cases with that ratio <= 1.5 | {_pct(np.mean(np.array(ratio) <= 1.5))} | |",
        f"| windows cover where the effect acts (median, min) | {_pct(np.median(cov))}, {_pct(np.min(cov))} | |",
        f"| window time where the effect moves the angle by more than the noise RMS (median, min) | {_pct(np.median(prec))}, {_pct(np.min(prec))} | |",
        f"| `none` recordings without any window | {quiet}/{len(none)} | all |",
        f"| answers flagged as not separable from another effect | {sum(bool(r.get('ambiguous_with')) for r in rows)}/{len(rows)} | |",
        f"| measurement filter read from the noise (zero_phase / causal / none) | {_pct(np.mean([r['filter'] == r['filter_found'] for r in rows]))} | |",
        f"| time per 90 s recording: median, max | {np.median(t90):.1f} s, {np.max(t90):.1f} s | <= 15 s |",
        f"| time per 30 s recording: median, max | {np.median(t30):.1f} s, {np.max(t30):.1f} s | |" if t30 else "",
        "",
        "Window coverage: share of the samples where the effect moves the clean angle by more than 3x "
        "the recorded noise RMS that fall inside a located window.", "",
        "## Confusion matrix (single effects and `none`; rows: truth, columns: `effect` answered)", "",
        "| truth \\ answer | " + " | ".join(short[x] for x in labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for t in labels:
        rs = [r for r in single + none if r["truth"][0] == t]
        lines.append(f"| {short[t]} | " + " | ".join(str(sum(r["effect"] == a for r in rs)) for a in labels) + " |")
    lines += ["", "## Cases", "",
              "| seed | leg | s | filter (read) | hams | truth (form) | answer | effects found | unexpl. | nominal -> corrected held-out NRMSD (%) | noise floor (%) | sizes true -> fitted | windows cover | time (s) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        f = r["fit"]
        truth = ", ".join(f"{short[t]} ({fm})" if fm else short[t] for t, fm in zip(r["truth"], r["forms"]))
        sz = "; ".join(f"{short[s['effect']]} {s['true']:.3g} -> {s['fitted']:.3g}" for s in r["sizes"])
        cov_s = "" if r["window_coverage"] is None else _pct(r["window_coverage"])
        chain = r["filter"] if r["filter"] == r["filter_found"] else f"{r['filter']} ({r['filter_found']})"
        lines.append(f"| {r['seed']} | {r['leg']} | {r['duration_s']:.0f} | {chain} | {'yes' if r['hamstrings'] else ''} | {truth} | {short[r['effect']]} | "
                     f"{', '.join(short[x] for x in r['found']) or 'none'} | {'yes' if r['unexplained'] else 'no'} | "
                     f"{f['heldout_nominal_nrmsd_pct']:.2f} -> {f['heldout_corrected_nrmsd_pct']:.2f} | "
                     f"{f['heldout_noise_floor_nrmsd_pct']:.2f} | {sz} | {cov_s} | {r['elapsed_s']:.1f} |")
    lines += ["", "## Recovered vs true sizes", "", "| effect | form | unit | true | fitted | error |", "|---|---|---|---|---|---|"]
    for s in sorted(sizes, key=lambda s: s["effect"]):
        lines.append(f"| {s['effect']} | {s['form']} | {SIZE_UNIT[s['effect']]} | {s['true']:.3g} | {s['fitted']:.3g} | {_pct(s['rel_err'])} |")
    return "\n".join(x for x in lines if x is not None) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fes_gym.diagnose.benchmark")
    ap.add_argument("--quick", action="store_true", help="every 6th case only")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--seed-base", type=int, default=1000, help="seed of the first case (others follow)")
    args = ap.parse_args(argv)
    numba.set_num_threads(1)  # the target is per core
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for spec in plan(args.quick, args.seed_base):
            row = run_case(spec, Path(tmp))
            rows.append(row)
            print(f"{row['seed']} {row['leg']} {row['truth']} -> {row['found']} unexplained={row['unexplained']} "
                  f"{row['elapsed_s']:.1f}s", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    # each draw keeps its own files: benchmark.* for the default seed base, benchmark_seed<N>.* for others
    stem = ("benchmark" if args.seed_base == 1000 else f"benchmark_seed{args.seed_base}") + ("_quick" if args.quick else "")
    (args.out / f"{stem}.json").write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    command = "python -m fes_gym.diagnose.benchmark" + (" --quick" if args.quick else "") + (
        f" --seed-base {args.seed_base}" if args.seed_base != 1000 else "")
    (args.out / f"{stem}.md").write_text(report(rows, command), encoding="utf-8")
    print(f"wrote {args.out / (stem + '.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
