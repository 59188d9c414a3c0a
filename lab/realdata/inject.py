"""Known effects added to a real session's later trials: does the diagnosis name each at its size, and no new physics?

Command line::

    python -m lab.realdata.inject FOLDER --out DIR [--last 5] [--template S6L]

The session is walked as ``python -m fes_gym.realdata`` walks it (identified on its recruitment curves, each later
trial forecast); then each of its last ``--last`` walked trials is diagnosed again against the same forecast model
with one known effect added to the recording (``INJECTIONS``): a sensor offset, a sensor drift, a lag of the whole
angle, and the PW column scaled (the stimulator delivering less than it logged). An injection is *found* when the
diagnosis names the effect it should (``expected``) and its size, less what the diagnosis of the trial as recorded
named (0 where it named nothing), is within the tolerance of the size added, and *clean* when no physics effect
appears that the trial as recorded did not show. ``size_less_own_fit`` and ``found_less_own_fit`` count the size
from the same effect's fit on the trial as recorded instead, named there or not: a real trial holds its own delay,
threshold, zero, which the forecast may have wrong before anything is added (a lag added to a trial 65 ms later
than the forecast is found at 215 ms by the first rule). For an effect that adds to the angle (a sensor's offset or
drift) the difference of two fits is the injection whenever the rest of the fit is the same: found by that rule
says the fit is stable, not that what the injected trial names is right. Writes DIR/injected.json and DIR/README.md. A
laboratory check: nothing in it is tuned, and the trials it runs on are the session's last (held out from whatever
was chosen on the session's earlier ones).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from fes_gym.diagnose import diagnose
from fes_gym.diagnose.effects import MEASUREMENT
from fes_gym.realdata.session import Model, load_session, run_session, session_parser
from lab.realdata.check import check_main


@dataclass(frozen=True)
class Injection:
    """One known effect: how it changes a recording, the effect (and parameter) it should be named as, the size
    added, and the tolerance on the size found (absolute, in the parameter's unit)."""

    name: str
    change: Callable  # (recording, leg's quadriceps c3 in us) -> recording
    expected: tuple[str, ...]  # effect names any of which names it
    parameter: str
    size: Callable  # (recording, c3_us) -> the size the named parameter should move by
    tolerance: Callable  # size -> allowed absolute error
    spread: str | None = None  # the session's trial spread (``fes_gym.realdata.spread``) in the same quantity


def _offset(rec, _c3_us):
    return replace(rec, knee_angle_deg=rec.knee_angle_deg + 3.0)


def _drift(rec, _c3_us):
    return replace(rec, knee_angle_deg=rec.knee_angle_deg + 2.0 * (rec.t_s - rec.t_s[0]) / 60.0)


def _lag(rec, _c3_us):
    return replace(rec, knee_angle_deg=np.interp(rec.t_s - 0.15, rec.t_s, rec.knee_angle_deg,
                                                 left=rec.knee_angle_deg[0]))


PW_SCALE = 1.15  # the log says 15 % more PW than the stimulator delivered


def _pw_scaled(rec, _c3_us):
    return replace(rec, pw_q_us=rec.pw_q_us * PW_SCALE)


INJECTIONS = (
    Injection("offset +3 deg", _offset, ("sensor_offset",), "offset_deg", lambda r, c: 3.0, lambda s: 1.0,
              "opening_rest_level_deg"),
    Injection("drift +2 deg/min", _drift, ("sensor_drift",), "drift_deg_per_min", lambda r, c: 2.0, lambda s: 1.0,
              "opening_rest_slope_deg_per_min"),
    Injection("angle lag +150 ms", _lag, ("electromechanical_delay",), "total_delay_ms", lambda r, c: 150.0,
              lambda s: 50.0, "quadriceps_delay_ms"),
    # the same delivered PW reads 15 % higher: the curve's half point moves by 15 % of where it was
    Injection("PW logged x1.15", _pw_scaled, ("recruitment_shift",), "threshold_shift_us",
              lambda r, c: (PW_SCALE - 1.0) * c, lambda s: 0.4 * abs(s)),
)


def _physics(effects: list[dict]) -> set[str]:
    return {e["effect"] for e in effects if e["effect"] != "none" and e.get("kind") != MEASUREMENT}


def _named(effects: list[dict], names: tuple[str, ...]) -> dict | None:
    return next((e for e in effects if e["effect"] in names), None)


def _fitted(candidates: list[dict], names: tuple[str, ...], parameter: str) -> float | None:
    """The parameter as the single-effect fit of one of ``names`` gave it (a diagnosis' ``candidates``)."""
    return next((c["parameters"][c["effect"]][parameter] for c in candidates
                 if c["effect"] in names and parameter in c["parameters"].get(c["effect"], {})), None)


def judge(inj: Injection, base: list[dict], injected: list[dict], size_added: float,
          base_candidates: list[dict] | None = None) -> dict:
    """Whether ``injected`` (a diagnosis' effects) names the injection at its size against ``base`` (the trial as
    recorded: its effects, and its ``candidates`` for the same effect's own fit), and which physics effects it
    names that ``base`` did not."""
    hit = _named(injected, inj.expected)
    before = _named(base, inj.expected)
    found_size = less_own_fit = None
    if hit is not None and inj.parameter in hit["parameters"]:
        named_was = before["parameters"].get(inj.parameter, 0.0) if before else 0.0
        fitted_was = _fitted(base_candidates or [], inj.expected, inj.parameter)
        found_size = hit["parameters"][inj.parameter] - named_was
        less_own_fit = hit["parameters"][inj.parameter] - (named_was if fitted_was is None else fitted_was)
    at_size = found_size is not None and abs(found_size - size_added) <= inj.tolerance(size_added)
    at_size_own_fit = less_own_fit is not None and abs(less_own_fit - size_added) <= inj.tolerance(size_added)
    new = sorted(_physics(injected) - _physics(base) - set(inj.expected))
    return {"injection": inj.name, "expected": list(inj.expected), "size_added": round(size_added, 3),
            "size_found": None if found_size is None else round(found_size, 3),
            "size_less_own_fit": None if less_own_fit is None else round(less_own_fit, 3), "named": hit is not None,
            "at_size": at_size, "new_physics": new, "found": at_size and not new,
            "found_less_own_fit": at_size_own_fit and not new,
            "effects": [e["effect"] for e in injected]}


def run(folder: Path, last: int, template: str, frequency_hz: float, progress) -> dict:
    t0 = time.perf_counter()
    session = run_session(load_session(folder, frequency_hz), template, progress, ding=False)  # the diagnosis only
    model = Model(session["ident"])
    rows = []
    for tr, rec in list(zip(session["trials"], session["recordings"]))[-last:]:
        delay_s = tr.delays_s["forecast"]["forecast"]  # the model in force: the delay the earlier trials taught
        leg, pw_q, pw_h, angle = model.for_diagnosis(rec, tr.forecast_capacity, delay_s)
        c3_us = leg.quadriceps.c3 * leg.pw_scale_us
        recorded = diagnose(leg, rec.t_s, pw_q, pw_h, angle, recorded_pw=True).to_json()  # for its candidates' fits
        for inj in INJECTIONS:
            progress(f"{tr.trial}: {inj.name}")
            changed = inj.change(rec, c3_us)
            leg, pw_q, pw_h, angle = model.for_diagnosis(changed, tr.forecast_capacity, delay_s)
            d = diagnose(leg, changed.t_s, pw_q, pw_h, angle, recorded_pw=True)
            row = judge(inj, tr.effects, [e.to_json() for e in d.effects], inj.size(rec, c3_us),
                        recorded["candidates"])
            rows.append({"trial": tr.trial, **row})
            progress(f"  {'found' if row['found'] else 'MISSED'}: {row['effects']}, size {row['size_found']} "
                     f"(added {row['size_added']}), new physics {row['new_physics']}")
    per = {inj.name: [r for r in rows if r["injection"] == inj.name] for inj in INJECTIONS}
    spread = session["trial_spread"]["quantities"]
    summary = {inj.name: {"found": sum(r["found"] for r in per[inj.name]),
                          "found_less_own_fit": sum(r["found_less_own_fit"] for r in per[inj.name]),
                          "of": len(per[inj.name]),
                          "smallest_told_apart": spread[inj.spread]["smallest_told_apart"] if inj.spread else None}
               for inj in INJECTIONS}
    total = sum(r["found"] for r in rows)
    return {"trials": [tr.trial for tr in session["trials"]][-last:], "rows": rows, "summary": summary,
            "found": total, "found_less_own_fit": sum(r["found_less_own_fit"] for r in rows), "of": len(rows),
            "found_pct": round(100.0 * total / max(len(rows), 1), 1),
            "elapsed_s": round(time.perf_counter() - t0, 1)}


def readme(result: dict, command: str) -> str:
    lines = ["# Known effects added to real trials", "",
             f"Made by `{command}` ({result['elapsed_s'] / 60:.1f} min; module docstring of `lab/realdata/inject.py` "
             "for the rule). Found: the expected effect named, its size (less what the trial as recorded named) "
             "within the tolerance, and no physics effect the recorded trial did not show. In brackets and in the "
             "last column: the size less the same effect's fit on the trial as recorded, named there or not (for a "
             "sensor's offset or drift that difference holds by construction whenever the fit is stable).", "",
             f"**{result['found']} of {result['of']} found ({result['found_pct']:g} %)**; less the recorded trial's "
             f"own fit: {result['found_less_own_fit']} of {result['of']}.", "",
             "The last column: the smallest change the session's own trials tell apart in the same quantity "
             "(`fes_gym/realdata/spread.py`: twice their spread): an injection below it is one the trials already "
             "differ by before anything is added.", "",
             "| injection | found | less the recorded trial's own fit | the session's smallest change told apart |",
             "|---|---|---|---|"]
    lines += [f"| {k} | {v['found']} of {v['of']} | {v['found_less_own_fit']} of {v['of']} | "
              f"{'-' if v.get('smallest_told_apart') is None else format(v['smallest_told_apart'], '.3g')} |"
              for k, v in result["summary"].items()]
    lines += ["", "| trial | injection | effects named | size found [less own fit] (added) | new physics | found | "
              "less own fit |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['trial']} | {r['injection']} | {', '.join(r['effects'])} | {r['size_found']} "
              f"[{r['size_less_own_fit']}] ({r['size_added']}) | {', '.join(r['new_physics']) or '—'} | "
              f"{'yes' if r['found'] else 'no'} | {'yes' if r['found_less_own_fit'] else 'no'} |"
              for r in result["rows"]]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = session_parser("python -m lab.realdata.inject", "Add known effects to a real session's last trials "
                            "and check that the diagnosis names each at its size.")
    parser.add_argument("--last", type=int, default=5, help="how many of the last walked trials (default 5)")
    return check_main(parser, argv, "injected.json", lambda args, progress: run(
        args.folder, max(1, args.last), args.template, args.frequency_hz, progress), readme)


if __name__ == "__main__":
    raise SystemExit(main())
