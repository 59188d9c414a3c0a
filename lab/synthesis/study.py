"""The synthesis study behind ``results/synthesis/`` (``python -m lab.synthesis.report``): strategies 1-3
on S6L's complete system, the reduced system on every leg, Table 2 in silico, online re-synthesis (MPC)
under fatigue, and the seed's findings judged on our model.

``run_study`` computes and returns a ``SynthesisStudy``; ``lab.synthesis.figures`` draws it and
``lab.synthesis.report`` writes it. Nothing here draws or writes files.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fes_gym import criteria
from fes_gym.subjects import SUBJECTS, load_subject
from fes_gym.synthesis.bench import plain_scipy_strategy1
from fes_gym.synthesis.mpc import MPCController, pattern_policy, run_closed_loop
from fes_gym.synthesis.runtime import single_threaded
from fes_gym.synthesis.strategies import (
    REDUCED_SAMPLE_S,
    TARGET_DEG,
    SynthesisResult,
    pattern_criteria,
    reduced,
    replay,
    strategy1,
    strategy2,
    strategy3,
)
from lab.findings import Finding
from lab.synthesis.table2 import Table2Row, hold_at_pw_max_deg, table2_row

COMPLETE_SYSTEM_LEG = "S6L"
QUICK_SAMPLE_S = 0.5  # --quick: coarser reduced-system samples
LBFGSB_MAX_BATCHES = 400
# pattern file stem of each complete-system run that is written
PATTERN_STEMS = {"strategy1_w1": "strategy1", "strategy2_w1": "strategy2", "strategy1_w2": "strategy1_w2",
                 "strategy3": "strategy3"}
# the findings a report refers back to, by name
LOWER_R_CO = "Strategy 3 has lower mean R_co than 1 and 2"
LOWEST_TORQUE_WEIGHTED_R_CO = "Diagnostic, not the paper's criterion: strategy 3 has the lowest torque-weighted R_co"
E_ART_CLOSER = "E_art of the three is much closer together than their E_mus"


@dataclass
class SynthesisStudy:
    """What ``run_study`` computed.

    complete : run key (strategy1_w1, strategy1_w2, strategy2_w1, strategy3) -> summary (criteria, solver
        figures, the pattern) on S6L's complete system.
    runs, sims : run key -> its ``SynthesisResult`` and the replayed simulation.
    plain_scipy : plain ``scipy.optimize.minimize`` on the strategy-1 problem (``plain_scipy_strategy1``).
    quasi_newton : summary of strategy 1 solved by L-BFGS-B on our gradients.
    reduced : leg -> summary of its reduced-system pattern; ``patterns``: leg -> the pattern itself.
    table2 : one ``Table2Row`` per leg.
    mpc : one row per leg (plant Fcm first and updated); ``mpc_traces``: (leg, plant fcm) -> (open loop,
        MPC, controller).
    findings : the seed's findings judged on our model.
    """

    complete: dict
    runs: dict
    sims: dict
    plain_scipy: dict
    quasi_newton: dict
    reduced: dict
    patterns: dict
    table2: list[Table2Row]
    mpc: list[dict]
    mpc_traces: dict
    findings: list[Finding] = field(default_factory=list)


def summary(r: SynthesisResult, crit: dict) -> dict:
    """The JSON summary of one solve: solver figures, criteria, the pattern and the strategy's extras."""
    return {"strategy": r.strategy, "weighting": r.weighting, "success": r.success, "message": r.message,
            "solve_time_s": r.solve_time_s, "iterations": r.n_iter, "rollout_batches": r.n_rollout_batches,
            "cost": r.cost, **crit, "pw_q_us": r.pw_q_us.tolist(), "pw_h_us": r.pw_h_us.tolist(), **r.extra}


def complete_system() -> tuple[dict, dict, dict]:
    """(summaries, results, simulations) of strategies 1 (both weightings), 2 and 3 on S6L."""
    leg = load_subject(COMPLETE_SYSTEM_LEG)
    runs = {
        "strategy1_w1": strategy1(leg, weighting=1), "strategy1_w2": strategy1(leg, weighting=2),
        "strategy2_w1": strategy2(leg, weighting=1), "strategy3": strategy3(leg),
    }
    sims, out = {}, {}
    for key, r in runs.items():
        sims[key] = replay(leg, r)
        out[key] = summary(r, pattern_criteria(sims[key], r.reference_deg))
        out[key]["final_angle_error_deg"] = float(sims[key].theta_deg[-1] - TARGET_DEG)  # all: same target
        moved = np.flatnonzero(sims[key].theta_deg < sims[key].theta_deg[0] - 1.0)  # 1 deg from the start
        out[key]["movement_start_s"] = float(sims[key].t_s[moved[0]]) if moved.size else float("nan")
    return out, runs, sims


def reduced_all(sample_s: float) -> tuple[dict, dict]:
    """(leg -> summary, leg -> pattern) of the reduced system on every first-identified leg."""
    out, patterns = {}, {}
    for name in SUBJECTS:
        leg = load_subject(name, "first")
        r = reduced(leg, sample_s=sample_s)
        crit = pattern_criteria(replay(leg, r), r.reference_deg)
        out[name] = {"success": r.success, "message": r.message, "solve_time_s": r.solve_time_s,
                     "iterations": r.n_iter, "rollout_batches": r.n_rollout_batches, "n_samples": len(r.pw_q_us),
                     "sample_s": r.sample_s, "amplitude_deg": criteria.repetitive_amplitude_deg(name),
                     "nrmsd_pct": crit["nrmsd_pct"], "e_mus": crit["e_mus"]}
        patterns[name] = r
    return out, patterns


def mpc_row(name: str, plant_fcm: str, pattern: SynthesisResult) -> tuple[dict, tuple]:
    """The open-loop pattern and the MPC on the leg with the ``plant_fcm`` Fcm, fatigue on: (row, traces)."""
    model = load_subject(name, "first")
    amp = criteria.repetitive_amplitude_deg(name)

    def ref_fn(t):
        return criteria.repetitive_reference(t, amp)

    open_loop = pattern_policy(pattern.pw_q_us, pattern.pw_h_us, pattern.sample_s)
    duration = pattern.duration_s
    plant = load_subject(name, plant_fcm)
    ol_fresh = run_closed_loop(plant, open_loop, ref_fn, duration)
    ol = run_closed_loop(plant, open_loop, ref_fn, duration, fatigue=True)
    ctrl = MPCController(model, ref_fn)
    mpc = run_closed_loop(plant, ctrl.act, ref_fn, duration, fatigue=True)
    hold_deg, ref_min_deg = hold_at_pw_max_deg(plant), float(ol.reference_deg.min())
    row = {
        "plant_fcm_n": plant.quadriceps.fcm_n, "plant_hold_at_pw_max_deg": hold_deg, "reference_min_deg": ref_min_deg,
        "out_of_reach": hold_deg > ref_min_deg,  # the reference is beyond the plant even at PW_max
        "true_fcm_factor_end": plant.quadriceps.fcm_n / model.quadriceps.fcm_n * float(mpc.mu_q[-1]),
        "open_loop_no_fatigue_nrmsd_pct": ol_fresh.nrmsd_pct, "open_loop_fatigue_nrmsd_pct": ol.nrmsd_pct,
        "mpc_fatigue_nrmsd_pct": mpc.nrmsd_pct, "final_mu_q_open_loop": float(ol.mu_q[-1]),
        "final_mu_q_mpc": float(mpc.mu_q[-1]), "final_fcm_scale_estimate": ctrl.fcm_scale,
        "replan_ms_mean": float(np.mean(ctrl.replan_ms)), "replan_ms_p95": float(np.percentile(ctrl.replan_ms, 95)),
        "replan_ms_max": float(np.max(ctrl.replan_ms)),
    }
    return row, (ol, mpc, ctrl)


def mpc_study(patterns: dict, legs) -> tuple[list[dict], dict]:
    """One row per leg: open loop and MPC on the plant with the first and the updated Fcm."""
    rows, traces = [], {}
    for name in legs:
        row = {"subject": name}
        for plant_fcm in ("first", "updated"):
            row[plant_fcm], traces[(name, plant_fcm)] = mpc_row(name, plant_fcm, patterns[name])
        rows.append(row)
    return rows, traces


def _spread(values: list[float]) -> float:
    return (max(values) - min(values)) / max(values)


def complete_system_findings(cs: dict) -> list[Finding]:
    """The seed's findings on the three strategies (Sect. 3.1, Figs. 3-5), judged on S6L."""
    s1, s1w2, s2, s3 = cs["strategy1_w1"], cs["strategy1_w2"], cs["strategy2_w1"], cs["strategy3"]
    e_art = [s1["e_art_w"], s2["e_art_w"], s3["e_art_w"]]
    e_mus = [s1["e_mus"], s2["e_mus"], s3["e_mus"]]
    return [
        Finding("Strategy 1 tracks the quintic", "NRMSD <= 2 %", {"nrmsd_pct": s1["nrmsd_pct"]},
                s1["nrmsd_pct"] <= 2),
        Finding("Strategy 3 ends at the target", "within 1 deg and 5 deg/s of 30 deg",
                {"final_theta_deg": s3["final_theta_deg"], "final_dtheta_deg_s": s3["final_dtheta_deg_s"]},
                abs(s3["final_theta_deg"] - TARGET_DEG) <= 1 and abs(s3["final_dtheta_deg_s"]) <= 5),
        Finding("Strategy 3 has clearly lower E_mus than 1 and 2", "E_mus < 0.9 x the lower of strategies 1, 2",
                {"e_mus_3": s3["e_mus"], "e_mus_1": s1["e_mus"], "e_mus_2": s2["e_mus"]},
                s3["e_mus"] < 0.9 * min(s1["e_mus"], s2["e_mus"])),
        Finding(LOWER_R_CO, "mean R_co below both",
                {"mean_r_co_3": s3["mean_r_co"], "mean_r_co_1": s1["mean_r_co"], "mean_r_co_2": s2["mean_r_co"]},
                s3["mean_r_co"] < min(s1["mean_r_co"], s2["mean_r_co"])),
        Finding(E_ART_CLOSER, "relative spread of E_art < 0.5 x that of E_mus",
                {"e_art_spread": _spread(e_art), "e_mus_spread": _spread(e_mus)},
                _spread(e_art) < 0.5 * _spread(e_mus)),
        Finding(LOWEST_TORQUE_WEIGHTED_R_CO, "torque-weighted R_co below both",
                {f"torque_weighted_r_co_{i}": s["torque_weighted_r_co"] for i, s in ((3, s3), (1, s1), (2, s2))},
                s3["torque_weighted_r_co"] < min(s1["torque_weighted_r_co"], s2["torque_weighted_r_co"])),
        Finding("weighting2 gives lower mean R_co than weighting1", "mean R_co below weighting1's",
                {"mean_r_co_w2": s1w2["mean_r_co"], "mean_r_co_w1": s1["mean_r_co"]},
                s1w2["mean_r_co"] < s1["mean_r_co"]),
        Finding("weighting2 gives a larger tracking error than weighting1", "NRMSD above weighting1's",
                {"nrmsd_w2_pct": s1w2["nrmsd_pct"], "nrmsd_w1_pct": s1["nrmsd_pct"]},
                s1w2["nrmsd_pct"] > s1["nrmsd_pct"]),
    ]


def table2_findings(rows: list[Table2Row]) -> list[Finding]:
    """The seed's Table 2 findings: the updated model is no worse, and S6L (Fcm unchanged) is equal."""
    s6l = next(r for r in rows if r.subject == "S6L")
    return [
        Finding("Table 2: the updated model is no worse than the first-identified one", "on every leg",
                {f"nrmsd_first_updated_{r.subject}_pct": (r.nrmsd_first_pct, r.nrmsd_updated_pct) for r in rows},
                all(r.nrmsd_updated_pct <= r.nrmsd_first_pct + 1e-9 for r in rows)),
        Finding("Table 2: S6L's two columns are equal", "model unchanged, same NRMSD",
                {"nrmsd_first_pct": s6l.nrmsd_first_pct, "nrmsd_updated_pct": s6l.nrmsd_updated_pct},
                not s6l.model_changed and s6l.nrmsd_updated_pct == s6l.nrmsd_first_pct),
    ]


def run_study(quick: bool = False, progress=print) -> SynthesisStudy:
    """Every solve and simulation of ``results/synthesis/`` (``quick``: coarser reduced-system samples and
    one MPC leg); ``progress`` gets a line after each stage."""
    with single_threaded():  # small linear algebra and short rollouts: threads only contend (runtime)
        complete, runs, sims = complete_system()
        progress("complete system done")
        plain = plain_scipy_strategy1()
        leg = load_subject(COMPLETE_SYSTEM_LEG)
        qn = strategy1(leg, solver="lbfgsb", max_batches=LBFGSB_MAX_BATCHES)  # the paper's quasi-Newton
        quasi_newton = summary(qn, pattern_criteria(replay(leg, qn), qn.reference_deg))
        red, patterns = reduced_all(QUICK_SAMPLE_S if quick else REDUCED_SAMPLE_S)
        progress("reduced done")
        rows = [table2_row(n, sample_s=patterns[n].sample_s, pattern_first=patterns[n])[0] for n in SUBJECTS]
        progress("table 2 done")
        mpc_rows, traces = mpc_study(patterns, SUBJECTS[:1] if quick else SUBJECTS)
    return SynthesisStudy(complete, runs, sims, plain, quasi_newton, red, patterns, rows, mpc_rows, traces,
                          complete_system_findings(complete) + table2_findings(rows))
