"""python -m lab.diagnose.long_benchmark [--duration S] [--seed-base N] — the diagnosis on 1-hour recordings.

One generated recording per effect that acts throughout a session (capacity, recruitment, delay, passive
torque, damping, the hamstrings' capacity, a sensor offset) and one without effect, each at 3600 s (the
model chosen on the first part, ``fes_gym.diagnose.long``) and, drawn from the same seed, at 90 s (the
benchmark's length, diagnosed whole), so that the two answers can be compared case by case. Each is
written as SPEC 5 CSV, read back and diagnosed on one thread (``benchmark.run_case``). Writes
results/diagnosis/benchmark_long.md and .json.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numba
import numpy as np

from fes_gym.cli.common import ArgumentParser, Outputs, finite_float, int_in, run
from fes_gym.diagnose.generator import FORMS
from fes_gym.subjects import SUBJECTS
from lab.diagnose.benchmark import OUT, run_case

THROUGHOUT = ("force_capacity_shift", "recruitment_shift", "electromechanical_delay", "passive_stiffness",
              "joint_damping", "hamstrings_capacity_shift", "sensor_offset", None)  # None: no effect
SHORT_S = 90.0


def plan(duration_s: float, seed_base: int) -> list[dict]:
    """Each effect of ``THROUGHOUT`` in its first form on a leg in turn, at ``duration_s`` and at 90 s."""
    cases = []
    for k, effect in enumerate(THROUGHOUT):
        spec = {"effects": [(effect, FORMS[effect][0])] if effect else [], "leg": SUBJECTS[k % len(SUBJECTS)],
                "seed": seed_base + k, "filter": "causal" if k % 4 == 1 else "zero_phase",
                "hamstrings": effect == "hamstrings_capacity_shift" or k % 3 == 2}
        cases += [dict(spec, duration_s=duration_s), dict(spec, duration_s=SHORT_S)]
    return cases


def _sizes(row: dict) -> str:
    return ", ".join(f"{s['effect']} {s['true']:.3g} -> {s['fitted']:.3g}" for s in row["sizes"]) or "-"


def _ratio(row: dict) -> float:
    """Held-out corrected NRMSD over the noise floor's there: 1 is a model as good as the noise allows."""
    f = row["fit"]
    return f["heldout_corrected_nrmsd_pct"] / max(f["heldout_noise_floor_nrmsd_pct"], 1e-9)


def markdown(rows: list[dict], command: str) -> str:
    long_rows = [r for r in rows if r["duration_s"] != SHORT_S]
    same = sum(r["found"] == s["found"] for r, s in zip(rows[::2], rows[1::2]))
    right = sum(set(r["found"]) == set(r["truth"]) - {"none"} or (not r["found"] and r["truth"] == ["none"])
                for r in long_rows)
    lines = [
        "# Diagnosis of long recordings", "",
        f"Made by `{command}` (one numba thread; CPU time per case, which other jobs do not change). "
        "Generated recordings (`fes_gym.diagnose.generator`) of each effect that acts throughout a session, "
        f"at {long_rows[0]['duration_s']:g} s and, from the same seed, at {SHORT_S:g} s. A recording over 600 s "
        "is diagnosed on its first 600 s and the chosen model then run over the whole (`fes_gym.diagnose.long`): "
        "its held-out part is everything after the first 420 s.", "",
        f"- long recordings whose effects found are the truth: {right}/{len(long_rows)}",
        f"- long and short recording of a seed with the same effects found: {same}/{len(long_rows)}",
        f"- held-out corrected NRMSD / noise floor, long recordings: median "
        f"{np.median([_ratio(r) for r in long_rows]):.2f}, max {max(_ratio(r) for r in long_rows):.2f}",
        f"- CPU time per long recording: median {np.median([r['elapsed_s'] for r in long_rows]):.0f} s, "
        f"max {max(r['elapsed_s'] for r in long_rows):.0f} s", "",
        "| seed | leg | s | truth | found | sizes true -> fitted | held-out NRMSD nominal -> corrected (%) | "
        "/ noise | time (s) |", "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        f = r["fit"]
        lines.append(f"| {r['seed']} | {r['leg']} | {r['duration_s']:g} | {'+'.join(r['truth'])} | "
                     f"{'+'.join(r['found']) or 'none'} | {_sizes(r)} | {f['heldout_nominal_nrmsd_pct']:.2f} -> "
                     f"{f['heldout_corrected_nrmsd_pct']:.2f} | {_ratio(r):.2f} | {r['elapsed_s']:.1f} |")
    return "\n".join(lines) + "\n"


def _main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="python -m lab.diagnose.long_benchmark")
    ap.add_argument("--duration", type=finite_float(600.0, 4 * 3600.0, lo_open=True), default=3600.0,
                    help="seconds of each long recording, in (600, 14400] (default 3600)")
    ap.add_argument("--seed-base", type=int_in(0), default=30000, help="seed of the first case (others follow)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    stem = "benchmark_long" + (f"_seed{args.seed_base}" if args.seed_base != 30000 else "")
    with Outputs() as outputs:
        outputs.folder(args.out, "--out")
        paths = {ext: outputs.file(args.out / f"{stem}.{ext}", "--out") for ext in ("json", "md")}
        numba.set_num_threads(1)
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for spec in plan(args.duration, args.seed_base):
                rows.append(run_case(spec, Path(tmp)))
                r = rows[-1]
                print(f"{r['seed']} {r['leg']} {r['duration_s']:g} s {r['truth']} -> {r['found']} "
                      f"{r['elapsed_s']:.1f}s", flush=True)
        paths["json"].write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
        command = "python -m lab.diagnose.long_benchmark" + (
            f" --duration {args.duration:g}" if args.duration != 3600.0 else "") + (
            f" --seed-base {args.seed_base}" if args.seed_base != 30000 else "")
        paths["md"].write_text(markdown(rows, command), encoding="utf-8")
    print(f"wrote {args.out / (stem + '.md')}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(_main, argv, prog="python -m lab.diagnose.long_benchmark")


if __name__ == "__main__":
    raise SystemExit(main())
