"""Does what the diagnosis names on a real trial change with the reference model? (issue 32 item 3)

Command line::

    python -m lab.realdata.reference_check FOLDER --out DIR [--template S6L]

The session is walked as ``python -m fes_gym.realdata`` walks it; then each walked trial is diagnosed again against
the identified leg as identified (capacity 1, the identified delay: no update), beside the walk's own diagnosis
against the forecast (the capacity and delay the earlier trials taught). A trial *agrees* when both name the same
physics effects (measurement effects aside: a sensor's zero is the same whatever the leg). Physics that one
reference names and the other does not is, on that trial, the reference's error read as the leg's. Writes
DIR/reference_check.json and DIR/README.md. A laboratory check: nothing in it is tuned.
"""

from __future__ import annotations

import time

from fes_gym.diagnose import diagnose
from fes_gym.diagnose.effects import MEASUREMENT
from fes_gym.realdata.session import Model, load_session, run_session, session_parser
from lab.realdata.check import check_main


def _physics(effects: list[dict]) -> list[str]:
    return sorted({f"{e['effect']}:{e.get('muscle', '')}".rstrip(":") for e in effects
                   if e["effect"] != "none" and e.get("kind") != MEASUREMENT})


def run(folder, template: str, frequency_hz: float, progress) -> dict:
    t0 = time.perf_counter()
    session = run_session(load_session(folder, frequency_hz), template, progress, ding=False)
    model = Model(session["ident"])
    rows = []
    for tr, rec in zip(session["trials"], session["recordings"]):
        progress(f"{tr.trial}: against the identified leg")
        leg, pw_q, pw_h, angle = model.for_diagnosis(rec, 1.0, model.identified_delay_s)
        identified = diagnose(leg, rec.t_s, pw_q, pw_h, angle, recorded_pw=True)
        forecast, as_identified = _physics(tr.effects), _physics([e.to_json() for e in identified.effects])
        rows.append({"trial": tr.trial, "forecast": forecast, "identified_leg": as_identified,
                     "agrees": forecast == as_identified})
    agree = sum(r["agrees"] for r in rows)
    return {"rows": rows, "agree": agree, "of": len(rows),
            "named_by_one_only": sum(1 for r in rows if bool(r["forecast"]) != bool(r["identified_leg"])),
            "elapsed_s": round(time.perf_counter() - t0, 1)}


def readme(result: dict, command: str) -> str:
    lines = ["# The named physics against two reference models", "",
             f"Made by `{command}` ({result['elapsed_s'] / 60:.1f} min; module docstring of "
             "`lab/realdata/reference_check.py` for the rule). Each walked trial diagnosed against the forecast "
             "(the walk's) and against the identified leg with no update; measurement effects aside.", "",
             f"**The same physics on {result['agree']} of {result['of']} trials**; physics named against one "
             f"reference only on {result['named_by_one_only']}.", "",
             "| trial | against the forecast | against the identified leg | same |", "|---|---|---|---|"]
    lines += [f"| {r['trial']} | {', '.join(r['forecast']) or 'none'} | {', '.join(r['identified_leg']) or 'none'} | "
              f"{'yes' if r['agrees'] else 'no'} |" for r in result["rows"]]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = session_parser("python -m lab.realdata.reference_check", "Diagnose a real session's walked trials "
                            "against the identified leg as well as the forecast: do the names change?")
    return check_main(parser, argv, "reference_check.json", lambda args, progress: run(
        args.folder, args.template, args.frequency_hz, progress), readme)


if __name__ == "__main__":
    raise SystemExit(main())
