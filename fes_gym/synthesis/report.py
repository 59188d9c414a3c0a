"""Regenerate everything under results/synthesis/: patterns, synthesis.md/json, table2.md, mpc.md and
the figures reproducing the seed's Figs. 3-5.

    python -m fes_gym.synthesis.report [--out results/synthesis] [--quick]

``--quick`` (for a smoke run) uses coarser reduced-system samples and one MPC leg.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fes_gym import criteria  # noqa: E402
from fes_gym.subjects import SUBJECTS, load_subject  # noqa: E402
from fes_gym.synthesis.bench import plain_scipy_strategy1  # noqa: E402
from fes_gym.synthesis.mpc import MPCController, pattern_policy, run_closed_loop  # noqa: E402
from fes_gym.synthesis.strategies import (  # noqa: E402
    REDUCED_SAMPLE_S, TARGET_DEG, pattern_criteria, reduced, replay, strategy1, strategy2, strategy3, write_pattern,
)
from fes_gym.synthesis.table2 import (  # noqa: E402
    PAPER_TABLE2, hold_at_pw_max_deg, rows_as_dicts, table2_markdown, table2_row,
)


COMMAND = ["python -m fes_gym.synthesis.report"]  # the command line that made the files, for their headers


def _summary(r, crit) -> dict:
    return {"strategy": r.strategy, "weighting": r.weighting, "success": r.success, "message": r.message,
            "solve_time_s": r.solve_time_s, "iterations": r.n_iter, "rollout_batches": r.n_rollout_batches,
            "cost": r.cost, **crit, "pw_q_us": r.pw_q_us.tolist(), "pw_h_us": r.pw_h_us.tolist(), **r.extra}


def torque_weighted_r_co(sim) -> float:
    """Diagnostic beside Eq. 17: the share of the muscle torque that opposes the other muscle,
    integral of 2 min(Tq, Th) over integral of (Tq + Th). Unlike the time average of Eq. 17 it gives
    no weight to instants where both torques are tiny."""
    tq, th = np.maximum(sim.tq_nm, 0.0), np.maximum(sim.th_nm, 0.0)
    return float(np.trapezoid(2.0 * np.minimum(tq, th), sim.t_s) / np.trapezoid(tq + th, sim.t_s))


def complete_system(out: Path) -> tuple[dict, dict]:
    leg = load_subject("S6L")
    runs = {
        "strategy1_w1": strategy1(leg, weighting=1), "strategy1_w2": strategy1(leg, weighting=2),
        "strategy2_w1": strategy2(leg, weighting=1), "strategy3": strategy3(leg),
    }
    sims, summary = {}, {}
    for key, r in runs.items():
        sims[key] = replay(leg, r)
        summary[key] = _summary(r, pattern_criteria(sims[key], r.reference_deg))
        summary[key]["torque_weighted_r_co"] = torque_weighted_r_co(sims[key])
        summary[key]["final_angle_error_deg"] = float(sims[key].theta_deg[-1] - TARGET_DEG)  # all: same target
        moved = np.flatnonzero(sims[key].theta_deg < sims[key].theta_deg[0] - 1.0)  # 1 deg from the start
        summary[key]["movement_start_s"] = float(sims[key].t_s[moved[0]]) if moved.size else float("nan")
        if r.success:
            name = {"strategy1_w1": "strategy1", "strategy2_w1": "strategy2"}.get(key, key)
            write_pattern(out / "patterns" / f"{name}_S6L.csv", r, leg)
    return summary, {"runs": runs, "sims": sims}


def fig3(data, path: Path) -> None:
    keys = ("strategy1_w1", "strategy2_w1", "strategy3")
    titles = ("Synthesis 1 (quintic)", "Synthesis 2 (Eq. 12 reference)", "Synthesis 3 (Eq. 13-14)")
    fig, ax = plt.subplots(3, 3, figsize=(12, 8), sharex=True)
    for c, (k, title) in enumerate(zip(keys, titles)):
        r, s = data["runs"][k], data["sims"][k]
        ts = np.arange(len(r.pw_q_us) + 1) * r.sample_s
        ax[0, c].step(ts, np.append(r.pw_q_us, r.pw_q_us[-1]) / 420.0, where="post", label="quadriceps")
        ax[0, c].step(ts, np.append(r.pw_h_us, r.pw_h_us[-1]) / 420.0, where="post", label="hamstrings")
        ax[0, c].set_title(title)
        ax[1, c].plot(s.t_s, s.tq_nm, label="Tq")
        ax[1, c].plot(s.t_s, s.th_nm, label="Th")
        ax[2, c].plot(s.t_s, s.theta_deg, label="simulated")
        if r.reference_deg is not None:
            ax[2, c].plot(s.t_s, r.reference_deg, "k--", label="reference")
        ax[2, c].set_xlabel("time (s)")
    ax[0, 0].set_ylabel("PW / PW_max")
    ax[1, 0].set_ylabel("torque (N m)")
    ax[2, 0].set_ylabel("knee angle (deg)")
    for a in ax.flat:
        a.legend(fontsize=7)
    fig.suptitle("S6L, complete system (cf. seed Fig. 3)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig4(data, path: Path) -> None:
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for k, lab in (("strategy1_w1", "weighting1"), ("strategy1_w2", "weighting2")):
        s, r = data["sims"][k], data["runs"][k]
        ax[0].plot(s.t_s, 100 * criteria.r_co(s.tq_nm, s.th_nm), label=lab)
        ax[1].plot(s.t_s, s.theta_deg - r.reference_deg, label=lab)
    ax[0].set_ylabel("co-contraction rate (%)")
    ax[1].set_ylabel("tracking error (deg)")
    for a in ax:
        a.set_xlabel("time (s)")
        a.legend()
    fig.suptitle("Weight coefficient effects, strategy 1, S6L (cf. seed Fig. 4)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig5(data, summary, path: Path) -> None:
    keys = ("strategy1_w1", "strategy2_w1", "strategy3")
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for i, k in enumerate(keys):
        s = data["sims"][k]
        ax[0].plot(s.t_s, 100 * criteria.r_co(s.tq_nm, s.th_nm), label=f"Synthesis {i + 1}")
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("co-contraction rate (%)")
    ax[0].legend()
    for j, crit in enumerate(("e_art_w", "e_mus")):
        vals = np.array([summary[k][crit] for k in keys])
        for i, v in enumerate(100 * vals / vals.max()):
            ax[1].bar(j * 4 + i, v, color=f"C{i}", label=f"Synthesis {i + 1}" if j == 0 else None)
    ax[1].set_xticks([1, 5], ["E_art", "E_mus"])
    ax[1].set_ylabel("normalised energetic criteria (%)")
    ax[1].legend()
    fig.suptitle("Comparison of the three strategies, S6L (cf. seed Fig. 5)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def reduced_all(out: Path, sample_s: float) -> tuple[dict, dict]:
    summary, patterns = {}, {}
    for name in SUBJECTS:
        leg = load_subject(name, "first")
        r = reduced(leg, sample_s=sample_s)
        crit = pattern_criteria(replay(leg, r), r.reference_deg)
        summary[name] = {"success": r.success, "message": r.message, "solve_time_s": r.solve_time_s,
                         "iterations": r.n_iter, "rollout_batches": r.n_rollout_batches, "n_samples": len(r.pw_q_us),
                         "sample_s": r.sample_s, "amplitude_deg": criteria.repetitive_amplitude_deg(name),
                         "nrmsd_pct": crit["nrmsd_pct"], "e_mus": crit["e_mus"]}
        patterns[name] = r
        if r.success:
            write_pattern(out / "patterns" / f"reduced_{name}.csv", r, leg)
    return summary, patterns


def mpc_study(patterns: dict, legs) -> tuple[list[dict], dict]:
    rows, traces = [], {}
    for name in legs:
        model = load_subject(name, "first")
        amp = criteria.repetitive_amplitude_deg(name)
        ref_fn = lambda t, amp=amp: criteria.repetitive_reference(t, amp)  # noqa: E731
        pat = patterns[name]
        open_loop = pattern_policy(pat.pw_q_us, pat.pw_h_us, pat.sample_s)
        duration = pat.duration_s
        row = {"subject": name}
        for plant_fcm in ("first", "updated"):
            plant = load_subject(name, plant_fcm)
            ol_fresh = run_closed_loop(plant, open_loop, ref_fn, duration)
            ol = run_closed_loop(plant, open_loop, ref_fn, duration, fatigue=True)
            ctrl = MPCController(model, ref_fn)
            mpc = run_closed_loop(plant, ctrl.act, ref_fn, duration, fatigue=True)
            row[plant_fcm] = {
                "plant_fcm_n": plant.quadriceps.fcm_n,
                "plant_hold_at_pw_max_deg": hold_at_pw_max_deg(plant), "reference_min_deg": float(ol.reference_deg.min()),
                "true_fcm_factor_end": plant.quadriceps.fcm_n / model.quadriceps.fcm_n * float(mpc.mu_q[-1]),
                "open_loop_no_fatigue_nrmsd_pct": ol_fresh.nrmsd_pct, "open_loop_fatigue_nrmsd_pct": ol.nrmsd_pct,
                "mpc_fatigue_nrmsd_pct": mpc.nrmsd_pct, "final_mu_q_open_loop": float(ol.mu_q[-1]),
                "final_mu_q_mpc": float(mpc.mu_q[-1]), "final_fcm_scale_estimate": ctrl.fcm_scale,
                "replan_ms_mean": float(np.mean(ctrl.replan_ms)), "replan_ms_p95": float(np.percentile(ctrl.replan_ms, 95)),
                "replan_ms_max": float(np.max(ctrl.replan_ms)),
            }
            traces[(name, plant_fcm)] = (ol, mpc, ctrl)
        rows.append(row)
    return rows, traces


def fig_mpc(traces, path: Path) -> None:
    keys = list(traces)
    fig, ax = plt.subplots(len(keys), 1, figsize=(10, 2.2 * len(keys)), sharex=True, squeeze=False)
    for a, key in zip(ax[:, 0], keys):
        ol, mpc, _ = traces[key]
        a.plot(ol.t_s, ol.reference_deg, "k--", lw=1, label="reference")
        a.plot(ol.t_s, ol.theta_deg, label=f"open loop ({ol.nrmsd_pct:.1f} %)")
        a.plot(mpc.t_s, mpc.theta_deg, label=f"MPC ({mpc.nrmsd_pct:.1f} %)")
        a.set_ylabel(f"{key[0]} ({key[1]})\nangle (deg)")
        a.legend(fontsize=7, loc="lower right")
    ax[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Repetitive task with fatigue on: open-loop pattern vs MPC (plant: leg with the Fcm named)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fes_gym.synthesis.report", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/synthesis")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    COMMAND[0] = " ".join(["python -m fes_gym.synthesis.report", *(sys.argv[1:] if argv is None else argv)])
    out = Path(args.out)
    (out / "patterns").mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    summary, data = complete_system(out)
    fig3(data, out / "fig3_strategies.png")
    fig4(data, out / "fig4_weighting.png")
    fig5(data, summary, out / "fig5_criteria.png")
    print(f"complete system done ({time.perf_counter() - t0:.0f} s)", flush=True)
    plain = plain_scipy_strategy1()
    leg = load_subject("S6L")
    qn = strategy1(leg, solver="lbfgsb", max_batches=400)  # the paper's quasi-Newton on the same gradients
    quasi_newton = _summary(qn, pattern_criteria(replay(leg, qn), qn.reference_deg))
    red, patterns = reduced_all(out, 0.5 if args.quick else REDUCED_SAMPLE_S)
    print(f"reduced done ({time.perf_counter() - t0:.0f} s)", flush=True)
    rows = [table2_row(n, sample_s=patterns[n].sample_s, pattern_first=patterns[n])[0] for n in SUBJECTS]
    (out / "table2.md").write_text(TABLE2_HEAD + table2_markdown(rows) + TABLE2_TAIL.format(command=COMMAND[0]))
    print(f"table 2 done ({time.perf_counter() - t0:.0f} s)", flush=True)
    mpc_rows, traces = mpc_study(patterns, SUBJECTS[:1] if args.quick else SUBJECTS)
    fig_mpc(traces, out / "fig_mpc.png")
    (out / "mpc.md").write_text(mpc_markdown(mpc_rows))
    result = {"complete_system_S6L": summary, "plain_scipy_strategy1": plain,
              "strategy1_w1_lbfgsb": quasi_newton, "reduced": red,
              "table2": rows_as_dicts(rows), "table2_paper": PAPER_TABLE2, "mpc": mpc_rows}
    (out / "synthesis.json").write_text(json.dumps(result, indent=1, default=float))
    (out / "synthesis.md").write_text(synthesis_markdown(result))
    print(f"all done ({time.perf_counter() - t0:.0f} s)")
    return 0


TABLE2_HEAD = """# Table 2 in silico

Reduced system (quadriceps only, Eq. 18) on the repetitive reference. "Firstly identified": pattern
synthesised on the first-identified leg, applied to the validation-day leg (SPEC 3's "updated" Fcm).
"Updated": Fcm fitted (1-D least squares) to the validation-day leg's response to a fixed
identification profile, pattern re-synthesised on that model and applied to the validation-day leg.
No noise, no fatigue: the validation-day leg differs from the model in Fcm only.

"""
TABLE2_TAIL = """
Regenerate: `{command}`.
"""


def mpc_markdown(rows) -> str:
    head = ("# Online synthesis (MPC) on the repetitive task, fatigue on\n\n"
            f"Regenerate: `{COMMAND[0]}` (this file, `fig_mpc.png`, and the `mpc` entry of\n"
            "`synthesis.json`).\n\n"
            "Controller: `fes_gym.synthesis.mpc.MPCController`, planning with the first-identified leg (no\n"
            "fatigue in its model), horizon 1.2 s in 0.2 s blocks, re-plan every 50 ms (4 Gauss-Newton batches\n"
            "at most, warm start), Fcm factor re-estimated from the last 1 s of measured angle. Plant: the leg\n"
            "with the Fcm named, SPEC 2 fatigue on (defaults), SPEC 4 amplitude (40 deg, S9R 25 deg), 3 cycles\n"
            "(24 s). Open loop: the reduced-system pattern of the first-identified leg (`patterns/reduced_<leg>.csv`).\n"
            "NRMSD (%) at the 50 ms control instants. \"Hold at PW_max\": the angle the plant holds after 6 s of\n"
            "PW_max from rest (no fatigue); where it is above the reference's lowest angle the reference is out\n"
            "of reach of any controller, and the NRMSD left is the actuator's limit, not the controller's.\n\n"
            "| leg | plant Fcm (N) | hold at PW_max / ref. min (deg) | open loop, no fatigue | open loop, fatigue | "
            "MPC, fatigue | final mu_q (OL / MPC) | Fcm factor: estimate / true at end | re-plan ms mean / p95 / max |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        for fcm in ("first", "updated"):
            d = r[fcm]
            reach = "" if d["plant_hold_at_pw_max_deg"] <= d["reference_min_deg"] else " **out of reach**"
            lines.append(f"| {r['subject']} | {fcm} {d['plant_fcm_n']:g} | {d['plant_hold_at_pw_max_deg']:.1f} / "
                         f"{d['reference_min_deg']:.1f}{reach} | {d['open_loop_no_fatigue_nrmsd_pct']:.2f} | "
                         f"{d['open_loop_fatigue_nrmsd_pct']:.2f} | {d['mpc_fatigue_nrmsd_pct']:.2f} | "
                         f"{d['final_mu_q_open_loop']:.3f} / {d['final_mu_q_mpc']:.3f} | "
                         f"{d['final_fcm_scale_estimate']:.3f} / {d['true_fcm_factor_end']:.3f} | "
                         f"{d['replan_ms_mean']:.1f} / {d['replan_ms_p95']:.1f} / {d['replan_ms_max']:.1f} |")
    return (head + "\n".join(lines) + "\n\nRe-plan times are wall-clock on the machine that generated this file "
            "(shared, 2 cores); the\nbenchmark (`fes_gym.synthesis.bench`, `python -m fes_gym.bench`) measures them alone.\n")


def synthesis_markdown(res) -> str:
    cs = res["complete_system_S6L"]
    lines = ["# Synthesis results (S6L complete system; reduced system on all legs)", "",
             f"Regenerate: `{COMMAND[0]}` (patterns in `patterns/`).", "",
             "| run | success | E_art (W) | E_mus | mean R_co | torque-weighted R_co | NRMSD (%) | final angle (deg) | final velocity (deg/s) | solve (s) | iterations | rollout batches |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, d in cs.items():
        lines.append(f"| {k} | {d['success']} | {d['e_art_w']:.4f} | {d['e_mus']:.4f} | {d['mean_r_co']:.4f} | {d['torque_weighted_r_co']:.4f} | "
                     f"{d.get('nrmsd_pct', float('nan')):.3f} | {d['final_theta_deg']:.3f} | {d['final_dtheta_deg_s']:.3f} | "
                     f"{d['solve_time_s']:.2f} | {d['iterations']} | {d['rollout_batches']} |")
    p = res["plain_scipy_strategy1"]
    lines += ["", f"Plain `scipy.optimize.minimize(method='L-BFGS-B')` with its default finite differences on the same "
              f"strategy-1 problem: {p['solve_time_s']:.2f} s, {p['nfev']} cost evaluations, NRMSD {p['nrmsd_pct']:.2f} %, "
              f"message: {p['message']}.", ""]
    q, s1_ = res["strategy1_w1_lbfgsb"], cs["strategy1_w1"]
    lines += [f"L-BFGS-B (`solver=\"lbfgsb\"`, the paper's quasi-Newton) on our batched forward-difference gradients, "
              f"same problem, 400 batches at most: success {q['success']} ({q['message']}), {q['rollout_batches']} batches, "
              f"{q['solve_time_s']:.2f} s, NRMSD {q['nrmsd_pct']:.3f} %, E_mus {q['e_mus']:.4f}, mean R_co {q['mean_r_co']:.4f}. "
              f"The trust-region Gauss-Newton used for the results: cost {s1_['cost']:.4g} in {s1_['rollout_batches']} batches "
              f"against L-BFGS-B's {q['cost']:.4g} in {q['rollout_batches']}.",
              "", "## The paper's findings on our model", ""]
    s1, s1w2, s2, s3 = cs["strategy1_w1"], cs["strategy1_w2"], cs["strategy2_w1"], cs["strategy3"]
    def ok(b):
        return "holds" if b else "**does not hold**"
    e_art = [s1["e_art_w"], s2["e_art_w"], s3["e_art_w"]]
    e_mus = [s1["e_mus"], s2["e_mus"], s3["e_mus"]]
    spread = lambda v: (max(v) - min(v)) / max(v)  # noqa: E731
    lines += [
        f"- Strategy 1 tracks the quintic with NRMSD <= 2 %: {ok(s1['nrmsd_pct'] <= 2)} ({s1['nrmsd_pct']:.3f} %).",
        f"- Strategy 3 ends within 1 deg and 5 deg/s of the target: {ok(abs(s3['final_theta_deg'] - 30) <= 1 and abs(s3['final_dtheta_deg_s']) <= 5)} "
        f"({s3['final_theta_deg']:.3f} deg, {s3['final_dtheta_deg_s']:.3f} deg/s).",
        f"- Strategy 3 has clearly lower E_mus than 1 and 2: {ok(s3['e_mus'] < 0.9 * min(s1['e_mus'], s2['e_mus']))} "
        f"({s3['e_mus']:.4f} vs {s1['e_mus']:.4f}, {s2['e_mus']:.4f}).",
        f"- Strategy 3 has lower mean R_co than 1 and 2: {ok(s3['mean_r_co'] < min(s1['mean_r_co'], s2['mean_r_co']))} "
        f"({s3['mean_r_co']:.4f} vs {s1['mean_r_co']:.4f}, {s2['mean_r_co']:.4f}).",
        f"- E_art of the three is much closer together than their E_mus: {ok(spread(e_art) < 0.5 * spread(e_mus))} "
        f"(relative spread {spread(e_art):.3f} vs {spread(e_mus):.3f}).",
        f"- weighting2 gives lower mean R_co than weighting1: {ok(s1w2['mean_r_co'] < s1['mean_r_co'])} "
        f"({s1w2['mean_r_co']:.4f} vs {s1['mean_r_co']:.4f}); and a larger tracking error: "
        f"{ok(s1w2['nrmsd_pct'] > s1['nrmsd_pct'])} ({s1w2['nrmsd_pct']:.3f} % vs {s1['nrmsd_pct']:.3f} %).",
    ]
    t2 = res["table2"]
    s6l = next(r for r in t2 if r["subject"] == "S6L")
    lines.append(f"- Table 2: the updated-model column is no worse than the first-identified one for every leg: "
                 f"{ok(all(r['nrmsd_updated_pct'] <= r['nrmsd_first_pct'] + 1e-9 for r in t2))}; equal for S6L: "
                 f"{ok(not s6l['model_changed'] and s6l['nrmsd_updated_pct'] == s6l['nrmsd_first_pct'])} "
                 f"({s6l['nrmsd_first_pct']:.2f} % and {s6l['nrmsd_updated_pct']:.2f} %).")
    slsqp = next((m for m in s3["message"].split("; ") if m.startswith("SLSQP")), "SLSQP: not run")
    lines.append(f"- Solver of strategy 3: the pattern comes from the {s3['result_from']} stage ({slsqp}); "
                 + ("the SQP stage did not give a pattern that meets Eq. 14, so the result is the penalty "
                    "continuation's (least squares, trust region), checked against every Eq. 14 constraint on the "
                    "pattern as written." if s3["result_from"] != "SLSQP" else "SLSQP met every Eq. 14 constraint."))
    lines += ["", "### Where our model disagrees", ""]
    if s3["mean_r_co"] >= min(s1["mean_r_co"], s2["mean_r_co"]):
        lines += [
            f"- Co-contraction: strategy 3's mean R_co (Eq. 17, time average) is {s3['mean_r_co']:.3f}, against "
            f"{s1['mean_r_co']:.3f} (strategy 1) and {s2['mean_r_co']:.3f} (strategy 2): the paper's lower co-contraction "
            "of strategy 3 is **not** reproduced. The pattern (`synthesis.json`, `strategy3.pw_q_us`/`pw_h_us`) "
            "keeps both muscles at near-threshold PW (a few us; torques ~0.1 N m each) while the leg waits near rest "
            f"(it moves 1 deg only at t = {s3['movement_start_s']:.2f} s), then extends it in what is left of the 5 s; such pulses cost almost nothing in Eq. 13 (alpha^2 ~ 5e-4) and Eq. 17 divides "
            "by Tq + Th, so two tiny opposing torques count as full co-contraction for as long as they last.",
            f"  Weighting each instant by its torque (the diagnostic column) gives {s3['torque_weighted_r_co']:.3f} "
            f"vs {s1['torque_weighted_r_co']:.3f} and {s2['torque_weighted_r_co']:.3f}"
            + (": by that measure strategy 3 co-contracts least, but that is not the paper's criterion."
               if s3["torque_weighted_r_co"] < min(s1["torque_weighted_r_co"], s2["torque_weighted_r_co"])
               else ": strategy 3 is not lower by that measure either.")
            + " The model is not tuned to force the finding; `tests/test_synthesis.py::"
            "test_strategy3_has_lower_cocontraction` is a strict xfail recording it.",
        ]
    lines.append(f"- E_art: {s1['e_art_w']:.4f}, {s2['e_art_w']:.4f}, {s3['e_art_w']:.4f} W (strategies 1, 2, 3); "
                 "for a monotone 90 -> 30 deg movement most of Eq. 15 is the work against gravity, which does not "
                 f"depend on the path: relative spread {spread(e_art):.3f} against {spread(e_mus):.3f} for E_mus.")
    lines.append(f"- Strategy 2's reference lowers Eq. 12 only from {cs['strategy2_w1']['reference']['eq12_quintic_j']:.4f} "
                 f"to {cs['strategy2_w1']['reference']['eq12_j']:.4f} J (same reason); its E_mus is "
                 f"{s2['e_mus']:.4f} vs {s1['e_mus']:.4f} for strategy 1.")
    far = [r["subject"] for r in t2 if r["day_hold_at_pw_max_deg"] > r["reference_min_deg"]]
    lines.append("- Table 2 (`table2.md`): in silico the validation-day leg differs from the model in Fcm only (no "
                 f"noise, no other model error), so our first-identified NRMSD for S6L ({s6l['nrmsd_first_pct']:.2f} %) is "
                 "far below the paper's (8.46 %)" + (
                     f"; for {', '.join(far)} the updated column stays high because the validation-day quadriceps "
                     "cannot hold the reference's lowest angle even at PW_max: that error is the actuator's limit."
                     if far else "."))
    lines += ["", "## Reduced system (quadriceps only, Eq. 18, repetitive reference, first-identified legs)", "",
              "| leg | A (deg) | samples | NRMSD (%) | E_mus | solve (s) | batches | success |", "|---|---|---|---|---|---|---|---|"]
    for n, d in res["reduced"].items():
        lines.append(f"| {n} | {d['amplitude_deg']:g} | {d['n_samples']} x {d['sample_s']:g} s | {d['nrmsd_pct']:.2f} | "
                     f"{d['e_mus']:.4f} | {d['solve_time_s']:.1f} | {d['rollout_batches']} | {d['success']} |")
    lines += ["", "Solve times are wall-clock on the shared 2-core machine that generated this file; see the benchmark for", "timings measured alone.", ""]
    return "\n".join(lines) + NOTES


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
- Strategy 3 (Eqs. 13-14): penalty continuation by Gauss-Newton (penalty 0, 10, 100, 1000), then SLSQP
  with the constraints themselves; the result is the first of the two that meets Eq. 14. Eq. 14's
  bounds are plausible values (the paper gives none): 25 deg <= theta <= 91 deg, |theta'| <= 60 deg/s,
  theta' <= 0.5 deg/s (one direction, with slack since theta' = 0 at rest), final angle within 0.5 deg
  and final velocity within 2 deg/s, path constraints every 0.05 s.
- Strategy 2: Eq. 12 minimised over the quintic plus 4 polynomial corrections that keep zero angle,
  velocity and acceleration offsets at both ends (Nelder-Mead); Gamma_a from inverse dynamics (Eq. 2).
  Gravity work is path-independent for a monotone movement, so Eq. 12 barely separates trajectories.
- A PW below 1 us is not delivered (plausible stimulator resolution): without this the optimiser uses
  the model's jump at PW = 0+ (any delivered pulse recruits c1/(1+exp(c2 c3)) = 1.8 % of the fibres).
  Even so, near-threshold pulses cost almost nothing in Eq. 13 (alpha^2 ~ 5e-4), and the solutions keep
  some; Eq. 17 normalises by the total torque, so small opposing torques still count as co-contraction.
"""


if __name__ == "__main__":
    sys.exit(main())
