"""Regenerate everything under results/synthesis/: patterns, synthesis.md/json, table2.md, mpc.md and
the figures reproducing the seed's Figs. 3-5.

    python -m lab.synthesis.report [--out results/synthesis] [--quick]

``--quick`` (for a smoke run) uses coarser reduced-system samples and one MPC leg. The study is
``lab.synthesis.study`` (it computes and judges), the figures ``lab.synthesis.figures``; this
module renders the markdown from the study's data and writes the files.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

from fes_gym.cli.common import ArgumentParser, Outputs, run
from fes_gym.subjects import SUBJECTS, TABLE2_NRMSD_PCT, load_subject
from fes_gym.synthesis.strategies import write_pattern
from lab.findings import Finding, holds_text, measured_text
from lab.synthesis.study import (
    COMPLETE_SYSTEM_LEG,
    E_ART_CLOSER,
    LOWER_R_CO,
    LOWEST_TORQUE_WEIGHTED_R_CO,
    PATTERN_STEMS,
    SynthesisStudy,
    run_study,
)
from lab.synthesis.table2 import Table2Row, paper_table2, rows_as_dicts

PROG = "python -m lab.synthesis.report"
TABLE2_HEAD = """# Table 2 in silico

Reduced system (quadriceps only, Eq. 18) on the repetitive reference. "Firstly identified": pattern
synthesised on the first-identified leg, applied to the validation-day leg (SPEC 3's "updated" Fcm).
"Updated": Fcm fitted (1-D least squares) to the validation-day leg's response to a fixed
identification profile, pattern re-synthesised on that model and applied to the validation-day leg.
No noise, no fatigue: the validation-day leg differs from the model in Fcm only.

"""

# how each measured quantity of a finding is written: label, format, unit
MEASURED_FORMAT = {
    "nrmsd_pct": ("NRMSD", ".3f", " %"), "final_theta_deg": ("final angle", ".3f", " deg"),
    "final_dtheta_deg_s": ("final velocity", ".3f", " deg/s"),
    "e_art_spread": ("relative spread of E_art", ".3f", ""), "e_mus_spread": ("of E_mus", ".3f", ""),
    "mean_r_co_w2": ("mean R_co weighting2", ".4f", ""), "mean_r_co_w1": ("weighting1", ".4f", ""),
    "nrmsd_w2_pct": ("NRMSD weighting2", ".3f", " %"), "nrmsd_w1_pct": ("weighting1", ".3f", " %"),
    "nrmsd_first_pct": ("NRMSD first", ".2f", " %"), "nrmsd_updated_pct": ("updated", ".2f", " %"),
    **{f"{key}_{i}": (f"{label} {i}", ".4f", "") for i in (1, 2, 3)
       for key, label in (("e_mus", "E_mus strategy"), ("mean_r_co", "mean R_co strategy"),
                          ("torque_weighted_r_co", "torque-weighted R_co strategy"))},
    **{f"nrmsd_first_updated_{leg}_pct": (f"{leg}", ".2f", " %") for leg in SUBJECTS},
}


def write_patterns(study: SynthesisStudy, patterns_dir: Path) -> None:
    """Every successful pattern as a SPEC 5 file: the complete-system runs and each leg's reduced system."""
    leg = load_subject(COMPLETE_SYSTEM_LEG)
    for key, stem in PATTERN_STEMS.items():
        if study.runs[key].success:
            write_pattern(patterns_dir / f"{stem}_{COMPLETE_SYSTEM_LEG}.csv", study.runs[key], leg)
    for name, r in study.patterns.items():
        if r.success:
            write_pattern(patterns_dir / f"reduced_{name}.csv", r, load_subject(name, "first"))


def study_json(study: SynthesisStudy) -> dict:
    """synthesis.json: every number of the study and its findings."""
    from dataclasses import asdict

    return {"complete_system_S6L": study.complete, "plain_scipy_strategy1": study.plain_scipy,
            "strategy1_w1_lbfgsb": study.quasi_newton, "reduced": study.reduced,
            "table2": rows_as_dicts(study.table2), "table2_paper": paper_table2(), "mpc": study.mpc,
            "findings": [asdict(f) for f in study.findings]}


def machine_note() -> str:
    return f"{os.cpu_count()} CPU cores, numba and BLAS at one thread"


def table2_markdown(rows: list[Table2Row]) -> str:
    """The seed's Table 2 layout, our in-silico figures beside the paper's."""
    names = [r.subject for r in rows]
    def avg(xs):
        return sum(xs) / len(xs)

    out = ["| Model version | Synthesis errors and the updated parameter | " + " | ".join(names) + " | NRMSD average |",
           "|---|---|" + "---|" * (len(names) + 1)]
    nan = (float("nan"), float("nan"))
    pf = [TABLE2_NRMSD_PCT.get(n, nan)[0] for n in names]
    pu = [TABLE2_NRMSD_PCT.get(n, nan)[1] for n in names]
    of = [r.nrmsd_first_pct for r in rows]
    ou = [r.nrmsd_updated_pct for r in rows]
    out.append("| Firstly identified model | NRMSD (%) | " + " | ".join(f"{o:.2f} ({p:g})" for o, p in zip(of, pf))
               + f" | {avg(of):.2f} ({avg(pf):.2f}) |")
    out.append("| | Fcm (N) | " + " | ".join(f"{r.fcm_first_n:g}" for r in rows) + " | |")
    out.append("| Updated model | NRMSD (%) | " + " | ".join(f"{o:.2f} ({p:g})" for o, p in zip(ou, pu))
               + f" | {avg(ou):.2f} ({avg(pu):.2f}) |")
    out.append("| | Fcm (N), fitted | " + " | ".join(
        (f"{r.fcm_fitted_n:.1f}" if r.model_changed else f"{r.fcm_first_n:g} (unchanged)") for r in rows) + " | |")
    out.append("| Validation-day leg | hold at PW_max / reference's lowest angle (deg) | " + " | ".join(
        f"{r.day_hold_at_pw_max_deg:.1f} / {r.reference_min_deg:.1f}"
        + (" (out of reach)" if r.out_of_reach else "") for r in rows) + " | |")
    return "\n".join(out) + "\n\nOurs first, the paper's in brackets.\n"


def mpc_markdown(rows: list[dict], command: str) -> str:
    head = ("# Online synthesis (MPC) on the repetitive task, fatigue on\n\n"
            f"Regenerate: `{command}` (this file, `fig_mpc.png`, and the `mpc` entry of\n"
            "`synthesis.json`).\n\n"
            "Controller: `fes_gym.synthesis.mpc.MPCController`, planning with the first-identified leg (no\n"
            "fatigue in its model), horizon 1.2 s in 0.2 s blocks, re-plan every 50 ms (4 Gauss-Newton batches\n"
            "at most, warm start), Fcm factor re-estimated from the last 1 s of measured angle. Plant: the leg\n"
            "with the Fcm named, SPEC 2 fatigue on (defaults), SPEC 4 amplitude (40 deg, S9R 25 deg), 3 cycles\n"
            "(24 s). Open loop: the reduced-system pattern of the first-identified leg\n"
            "(`patterns/reduced_<leg>.csv`).\n"
            "NRMSD (%) at the 50 ms control instants. \"Hold at PW_max\": the angle the plant holds after 6 s of\n"
            "PW_max from rest (no fatigue); where it is above the reference's lowest angle the reference is out\n"
            "of reach of any controller, and the NRMSD left is the actuator's limit, not the controller's.\n\n"
            "| leg | plant Fcm (N) | hold at PW_max / ref. min (deg) | open loop, no fatigue | open loop, fatigue | "
            "MPC, fatigue | final mu_q (OL / MPC) | Fcm factor: estimate / true at end | "
            "re-plan ms mean / p95 / max |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        for fcm in ("first", "updated"):
            d = r[fcm]
            reach = " **out of reach**" if d["out_of_reach"] else ""
            lines.append(f"| {r['subject']} | {fcm} {d['plant_fcm_n']:g} | {d['plant_hold_at_pw_max_deg']:.1f} / "
                         f"{d['reference_min_deg']:.1f}{reach} | {d['open_loop_no_fatigue_nrmsd_pct']:.2f} | "
                         f"{d['open_loop_fatigue_nrmsd_pct']:.2f} | {d['mpc_fatigue_nrmsd_pct']:.2f} | "
                         f"{d['final_mu_q_open_loop']:.3f} / {d['final_mu_q_mpc']:.3f} | "
                         f"{d['final_fcm_scale_estimate']:.3f} / {d['true_fcm_factor_end']:.3f} | "
                         f"{d['replan_ms_mean']:.1f} / {d['replan_ms_p95']:.1f} / {d['replan_ms_max']:.1f} |")
    return (head + "\n".join(lines) + f"\n\nRe-plan times are wall-clock on the machine that generated this file "
            f"({machine_note()});\nthe benchmark (`fes_gym.synthesis.bench`, `python -m fes_gym.bench`) measures "
            "them alone.\n")


def complete_system_lines(res: dict, command: str) -> list[str]:
    cs = res["complete_system_S6L"]
    lines = ["# Synthesis results (S6L complete system; reduced system on all legs)", "",
             f"Regenerate: `{command}` (patterns in `patterns/`).", "",
             "| run | success | E_art (W) | E_mus | mean R_co | torque-weighted R_co | NRMSD (%) | final angle (deg) "
             "| final velocity (deg/s) | solve (s) | iterations | rollout batches |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, d in cs.items():
        nrmsd = f"{d['nrmsd_pct']:.3f}" if "nrmsd_pct" in d else "-"  # strategy 3 tracks no reference
        lines.append(f"| {k} | {d['success']} | {d['e_art_w']:.4f} | {d['e_mus']:.4f} | {d['mean_r_co']:.4f} | "
                     f"{d['torque_weighted_r_co']:.4f} | {nrmsd} | "
                     f"{d['final_theta_deg']:.3f} | {d['final_dtheta_deg_s']:.3f} | "
                     f"{d['solve_time_s']:.2f} | {d['iterations']} | {d['rollout_batches']} |")
    p = res["plain_scipy_strategy1"]
    q, s1 = res["strategy1_w1_lbfgsb"], cs["strategy1_w1"]
    return lines + [
        "", f"Plain `scipy.optimize.minimize(method='L-BFGS-B')` with its default finite differences on the same "
            f"strategy-1 problem: {p['solve_time_s']:.2f} s, {p['nfev']} cost evaluations, NRMSD "
            f"{p['nrmsd_pct']:.2f} %, message: {p['message']}.", "",
        f"L-BFGS-B (`solver=\"lbfgsb\"`, the paper's quasi-Newton) on our batched forward-difference gradients, "
        f"same problem, 400 batches at most per solve (the continuous one and each on/off re-solve): success "
        f"{q['success']} ({q['message']}), {q['rollout_batches']} batches, "
        f"{q['solve_time_s']:.2f} s, NRMSD {q['nrmsd_pct']:.3f} %, E_mus {q['e_mus']:.4f}, mean R_co "
        f"{q['mean_r_co']:.4f}. The trust-region Gauss-Newton used for the results: cost {s1['cost']:.4g} in "
        f"{s1['rollout_batches']} batches against L-BFGS-B's {q['cost']:.4g} in {q['rollout_batches']}."]


def findings_lines(findings: list[Finding], s3: dict) -> list[str]:
    lines = ["", "## The paper's findings on our model", ""]
    lines += [f"- {f.name} ({f.target}): {holds_text(f)} ({measured_text(f, MEASURED_FORMAT)})." for f in findings]
    slsqp = next((m for m in s3["message"].split("; ") if m.startswith("SLSQP")), "SLSQP: not run")
    lines.append(f"- Solver of strategy 3: the pattern comes from the {s3['result_from']} stage ({slsqp}); "
                 + ("the SQP stage did not give a pattern that meets Eq. 14, so the result is the penalty "
                    "continuation's (least squares, trust region), checked against every Eq. 14 constraint on the "
                    "pattern as written." if s3["result_from"] != "SLSQP" else "SLSQP met every Eq. 14 constraint."))
    return lines


def _hamstrings_used(d: dict) -> str:
    on = [(0.25 * i, pw) for i, pw in enumerate(d["pw_h_us"]) if pw > 0]
    listed = ", ".join(f"{pw:.1f} us from {t:.2f} s" for t, pw in on)
    return f"hamstrings in {len(on)} sample(s) ({listed})" if on else "no hamstrings"


def threshold_lines(cs: dict) -> list[str]:
    """What the stimulation threshold does to the patterns, in this run's numbers."""
    pw_min_us = load_subject(COMPLETE_SYSTEM_LEG).pw_min_us
    used = "; ".join(f"{k}: {_hamstrings_used(d)}" for k, d in cs.items())
    return ["", "### Co-contraction and the stimulation threshold", "",
            f"Every pattern delivers each pulse at 0 or at PW >= PW_min ({pw_min_us:.2f} us on "
            f"{COMPLETE_SYSTEM_LEG}: the PW at which Eq. 3 recruits 5 %; written PW never fall below it), the "
            "choice made inside the optimisation (`fes_gym/synthesis/pulses.py`). The patterns committed before "
            "the threshold held pulses of 2-24 us, each recruiting about 2 % of the fibres for almost no Eq. 13 "
            "cost, and two such opposing torques made Eq. 17 large while the leg waited near rest. "
            f"Now {used}. A delivered pulse recruits at least 5 %, so a muscle's smallest torque is no longer "
            "near zero; a tracking strategy that keeps a threshold hamstrings sample sets it against a "
            "threshold quadriceps torque where the reference asks for less than that torque."]


def co_contraction_lines(cs: dict, by_name: dict[str, Finding]) -> list[str]:
    """Where strategy 3's lower co-contraction is not reproduced: the numbers and the patterns behind them."""
    if by_name[LOWER_R_CO].holds:
        return []
    s1, s2, s3 = cs["strategy1_w1"], cs["strategy2_w1"], cs["strategy3"]
    torque_lowest = by_name[LOWEST_TORQUE_WEIGHTED_R_CO].holds
    return [
        f"- Co-contraction: strategy 3's mean R_co (Eq. 17, time average) is {s3['mean_r_co']:.3f}, against "
        f"{s1['mean_r_co']:.3f} (strategy 1) and {s2['mean_r_co']:.3f} (strategy 2): the paper's lower "
        "co-contraction of strategy 3 is **not** reproduced. Strategy 3 uses "
        f"{_hamstrings_used(s3)}, strategy 1 {_hamstrings_used(s1)}, strategy 2 {_hamstrings_used(s2)} "
        "(`synthesis.json`, `pw_h_us`).",
        f"  Weighted by Tq + Th: {s3['torque_weighted_r_co']:.3f} vs {s1['torque_weighted_r_co']:.3f} and "
        f"{s2['torque_weighted_r_co']:.3f}"
        + (": by that measure strategy 3 co-contracts least." if torque_lowest
           else ": strategy 3 is not lower by that measure either.")
        + " The model is not tuned to force the finding; `tests/test_synthesis.py::"
        "test_strategy3_has_lower_cocontraction` fails on such patterns.",
    ]


def disagreement_lines(res: dict, by_name: dict[str, Finding]) -> list[str]:
    cs, t2 = res["complete_system_S6L"], res["table2"]
    s1, s2, s3 = cs["strategy1_w1"], cs["strategy2_w1"], cs["strategy3"]
    spreads = by_name[E_ART_CLOSER].measured
    s6l = next(r for r in t2 if r["subject"] == "S6L")
    far = [r["subject"] for r in t2 if Table2Row(**r).out_of_reach]
    return ["", "### Where our model disagrees", "", *co_contraction_lines(cs, by_name),
            f"- E_art: {s1['e_art_w']:.4f}, {s2['e_art_w']:.4f}, {s3['e_art_w']:.4f} W (strategies 1, 2, 3); "
            "for a monotone 90 -> 30 deg movement most of Eq. 15 is the work against gravity, which does not "
            f"depend on the path: relative spread {spreads['e_art_spread']:.3f} against "
            f"{spreads['e_mus_spread']:.3f} for E_mus.",
            f"- Strategy 2's reference lowers Eq. 12 only from {s2['reference']['eq12_quintic_j']:.4f} "
            f"to {s2['reference']['eq12_j']:.4f} J (same reason); its E_mus is "
            f"{s2['e_mus']:.4f} vs {s1['e_mus']:.4f} for strategy 1.",
            "- Table 2 (`table2.md`): in silico the validation-day leg differs from the model in Fcm only (no "
            f"noise, no other model error), so our first-identified NRMSD for S6L ({s6l['nrmsd_first_pct']:.2f} %) "
            f"is far below the paper's ({TABLE2_NRMSD_PCT['S6L'][0]:g} %)" + (
                f"; for {', '.join(far)} the updated column stays high because the validation-day quadriceps "
                "cannot hold the reference's lowest angle even at PW_max: that error is the actuator's limit."
                if far else ".")]


def reduced_lines(res: dict) -> list[str]:
    lines = ["", "## Reduced system (quadriceps only, Eq. 18, repetitive reference, first-identified legs)", "",
             "| leg | A (deg) | samples | NRMSD (%) | E_mus | solve (s) | batches | success |",
             "|---|---|---|---|---|---|---|---|"]
    for n, d in res["reduced"].items():
        lines.append(f"| {n} | {d['amplitude_deg']:g} | {d['n_samples']} x {d['sample_s']:g} s | "
                     f"{d['nrmsd_pct']:.2f} | {d['e_mus']:.4f} | {d['solve_time_s']:.1f} | {d['rollout_batches']} | "
                     f"{d['success']} |")
    return lines + ["", f"Solve times are wall-clock on the machine that generated this file ({machine_note()}); "
                        "see the benchmark for", "timings measured alone.", ""]


def synthesis_markdown(res: dict, findings: list[Finding], command: str) -> str:
    """synthesis.md from the study's JSON and its findings."""
    by_name = {f.name: f for f in findings}
    s3 = res["complete_system_S6L"]["strategy3"]
    lines = (complete_system_lines(res, command) + findings_lines(findings, s3)
             + threshold_lines(res["complete_system_S6L"]) + disagreement_lines(res, by_name) + reduced_lines(res))
    return "\n".join(lines) + NOTES


def _write_study(study, folder: Path, command: str) -> None:
    """Figures, patterns, tables and the JSON of the study into ``folder``."""
    from lab.synthesis.figures import draw_study

    (folder / "patterns").mkdir()
    draw_study(study, folder)
    write_patterns(study, folder / "patterns")
    res = study_json(study)
    (folder / "table2.md").write_text(TABLE2_HEAD + table2_markdown(study.table2) + f"\nRegenerate: `{command}`.\n",
                                      encoding="utf-8")
    (folder / "mpc.md").write_text(mpc_markdown(study.mpc, command), encoding="utf-8")
    (folder / "synthesis.json").write_text(json.dumps(res, indent=1, default=float), encoding="utf-8")
    (folder / "synthesis.md").write_text(synthesis_markdown(res, study.findings, command), encoding="utf-8")


def main(argv=None) -> int:
    ap = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/synthesis")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    command = " ".join([PROG, *(sys.argv[1:] if argv is None else argv)])
    out = Path(args.out)
    with Outputs() as outputs:  # the folder checked before the study's minutes; every file moved in at the end
        outputs.folder(out, "--out", parents=True)
        t0 = time.perf_counter()
        study = run_study(args.quick, progress=lambda stage: print(f"{stage} ({time.perf_counter() - t0:.0f} s)",
                                                                    flush=True))
        with tempfile.TemporaryDirectory(prefix=".synthesis.", dir=out) as scratch:
            _write_study(study, Path(scratch), command)
            outputs.adopt(Path(scratch), out)
    print(f"all done ({time.perf_counter() - t0:.0f} s)")
    return 0


NOTES = """
## Method notes

- Variables z = PW/PW_max in [0, 1], n = 20 samples per muscle (0.25 s = 5 pulses each), start 10 %.
  Cost integrals trapezoidal on the 0.01 s grid, angles in degrees in the tracking terms (SPEC 4).
- Gradients: one rollout per variable, restarted from the nominal state checkpointed at the start of
  its sample (`fes_gym/synthesis/_kernels.py`, parallel), forward step 1e-2 on PW/PW_max (backward at
  PW_max). The same batch gives the Jacobian of the trajectory, so tracking (Eqs. 11, 18) is solved as
  the least-squares problem it is (`scipy.optimize.least_squares`, trust-region reflective: a
  Gauss-Newton model J^T J of the Hessian); `solver="lbfgsb"` gives the paper's quasi-Newton on the
  same gradients for comparison.
- Strategy 3 (Eqs. 13-14): penalty continuation by Gauss-Newton (penalty 0, 10, 100, 1000), the
  delivered samples chosen on the last penalty's merit, then SLSQP with the constraints themselves over
  those samples; the result is the first of the two that meets Eq. 14. Eq. 14's
  bounds are plausible values (the paper gives none): 25 deg <= theta <= 91 deg, |theta'| <= 60 deg/s,
  theta' <= 0.5 deg/s (one direction, with slack since theta' = 0 at rest), final angle within 0.5 deg
  and final velocity within 2 deg/s, path constraints every 0.03 s (off the 0.05 s pulse period, so
  the velocity ripple between pulses cannot slip between constraint rows).
- Strategy 2: Eq. 12 minimised over the quintic plus 4 polynomial corrections that keep zero angle,
  velocity and acceleration offsets at both ends (Nelder-Mead); Gamma_a from inverse dynamics (Eq. 2).
  Gravity work is path-independent for a monotone movement, so Eq. 12 barely separates trajectories.
- Stimulation threshold (`fes_gym/synthesis/pulses.py`): each sample is delivered at PW >= PW_min or
  not at all (leg key `pw_min_us`; default the PW at which Eq. 3 recruits 5 %, a plausible value: Eq. 3
  itself recruits c1/(1+exp(c2 c3)) = 1.8 % at any PW > 0). The continuous problem is solved first;
  each sample is then on (bounded below by PW_min) or off (0), the nearer of the two; the bounded
  problem is re-solved, and rounds of single switches (probed exactly with the other samples kept, and
  predicted by bounded linear least squares with them re-fitted) are re-solved while one lowers the
  merit (Eq. 11/18; the last penalty's merit for strategy 3). The MPC does one such round per re-plan.
"""



if __name__ == "__main__":
    sys.exit(run(main, prog=PROG))
