"""python -m lab.diagnose.calibration BENCHMARK.json [...] --out CALIBRATION.md — the evidence thresholds of
``core._select`` against the benchmark's own cases.

Every benchmark row holds the evidence its diagnosis weighed (``selection``: each single's gain over ``none``,
each pair's over its singles and over ``none``). This command reads those rows and reports, per class of case
(no physics, one effect, two effects, a small second effect), the gains of the right and of the wrong answers,
then decides every case again from its recorded gains under a grid of thresholds: how many `none` cases get an
effect, how many single-effect cases get a false pair, how many pairs are found. The thresholds in use are the
row marked; they are chosen where false pairs stay rare (<= 5 %) with a margin on both sides.
The re-decision uses the models each run fitted (pairs are tried only when the first effect leaves enough
above the noise), so it is exact at the thresholds in use and an estimate elsewhere.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fes_gym.cli.common import ArgumentParser, Outputs, UsageError, run
from fes_gym.diagnose import core

GRID_BIC = (0.0, 10.0, 30.0, 100.0, 300.0, 1000.0)  # thresholds tried (chi^2 units), first and pair steps alike
GRID_HELDOUT = (0.0, 10.0, 30.0, 100.0, 300.0)
GRID_REMOVED_PCT = (0.0, 10.0, 25.0, 40.0, 50.0, 60.0, 80.0, 95.0)  # the pair's removed share tried
PAIR_KEYS = ("bic_gain", "heldout_gain", "score_gain_over_first", "removed_pct", "vs_none")  # of each pair's evidence


def read_rows(paths: list[Path]) -> list[dict]:
    """The benchmark rows that carry their selection evidence (one-line error on a file that is not one)."""
    rows = []
    for p in paths:
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UsageError(f"{p}: not a readable benchmark JSON file ({exc})") from None
        if not isinstance(data, list) or not all(isinstance(r, dict) and "truth" in r for r in data):
            raise UsageError(f"{p}: not a benchmark JSON file (a list of rows with 'truth')")
        for r in data:
            pairs = r.get("selection", {}).get("pairs", {})
            key = "selection" if "selection" not in r else next(
                (k for g in pairs.values() for k in PAIR_KEYS if k not in g), None)
            if key:
                raise UsageError(f"{p}: row of seed {r.get('seed')} has no {key!r}: made by an older benchmark, "
                                 "rerun it")
        rows += data
    return rows


def _kind(r: dict) -> str:
    truth = r["truth"]
    if r.get("unmodelled"):
        return "outside"
    if r.get("part") == 3:
        return "small second"
    return "no effect" if truth == ["none"] else "single" if len(truth) == 1 else "pair"


def _first_ok(g: dict, t1: tuple[float, float]) -> bool:
    return core.first_supported(g["bic_gain"], g["heldout_gain"], g["heldout_ratio"], *t1)


def decide(sel: dict, t1: tuple[float, float], t2: tuple[float, float],
           removed_pct: float = core.PAIR_MIN_REMOVED_PCT) -> set[str]:
    """The effects a run's recorded evidence names under first-step thresholds ``t1`` (BIC, held-out gains), pair
    thresholds ``t2`` and a pair's least removed share ``removed_pct``: core's rules, on the JSON's numbers."""
    first = next((e for e, g in sel["singles"].items() if _first_ok(g, t1)), "")
    ok = [(g["score_gain_over_first"], k) for k, g in sel["pairs"].items()
          if _first_ok(g["vs_none"], t1)
          and core.pair_supported(g["bic_gain"], g["heldout_gain"], g["score_gain_over_first"], g["removed_pct"],
                                  *t2, removed_pct)]
    return set(max(ok)[1].split("+")) if ok else {first} - {""}


def _named_right(r: dict, named: set[str]) -> bool:
    """Whether the fitted effects named are the truth's (measurement effects found before the fit aside)."""
    return named == set(r["truth"]) - {"none", "outliers"}


def _grid_lines(rows: list[dict]) -> list[str]:
    """Every case decided again from its evidence under each pair of thresholds (both steps alike)."""
    kinds = {k: [r for r in rows if _kind(r) == k] for k in ("no effect", "single", "pair", "small second",
                                                              "outside")}
    lines = ["| BIC gain > | held-out chi^2 gain > | pair removes >= (%) | `none` cases naming an effect | "
             "single cases: right | single cases: false pairs | pairs: both found | small-second pairs: both found | "
             "outside the vocabulary: a pair named |", "|---|---|---|---|---|---|---|---|---|"]
    in_use = (core.PAIR_BIC_GAIN, core.PAIR_HELDOUT_GAIN, core.PAIR_MIN_REMOVED_PCT)
    grid = sorted({(b, h, in_use[2]) for b in GRID_BIC for h in GRID_HELDOUT}
                  | {(*in_use[:2], r) for r in GRID_REMOVED_PCT} | {in_use})
    for b, h, rm in grid:
        named = {id(r): decide(r["selection"], (b, h), (b, h), rm) for r in rows}
        none_named = sum(bool(named[id(r)] - {"sensor_offset", "sensor_drift"}) for r in kinds["no effect"])
        single_ok = sum(_named_right(r, named[id(r)]) for r in kinds["single"])
        false_pairs = sum(len(named[id(r)]) >= 2 for r in kinds["single"])
        found = [sum(set(r["truth"]) <= named[id(r)] for r in kinds[k]) for k in ("pair", "small second")]
        outside = sum(len(named[id(r)]) >= 2 for r in kinds["outside"])
        mark = " **(in use)**" if (b, h, rm) == in_use else ""
        lines.append(f"| {b:g}{mark} | {h:g} | {rm:g} | {none_named}/{len(kinds['no effect'])} (physics) | "
                     f"{single_ok}/{len(kinds['single'])} | {false_pairs}/{len(kinds['single'])} | "
                     f"{found[0]}/{len(kinds['pair'])} | {found[1]}/{len(kinds['small second'])} | "
                     f"{outside}/{len(kinds['outside'])} |")
    return lines


def _spread(values: list[float], fmt: str = "{:.0f}") -> str:
    """min, median, max."""
    return ", ".join(fmt.format(v) for v in (np.min(values), np.median(values), np.max(values))) if values else "none"


def _evidence_of(rows: list[dict]) -> dict[str, list[dict]]:
    """The gains of the right answers and of the strongest wrong ones, by class."""
    out: dict[str, list[dict]] = {"right first": [], "wrong first": [], "right pair": [], "wrong pair": [],
                                  "outside pair": []}
    for r in rows:
        sel, truth, kind = r["selection"], set(r["truth"]) - {"none", "outliers"}, _kind(r)
        for e, g in sel["singles"].items():
            if kind == "single" and {e} == truth:
                out["right first"].append(g)
            elif kind == "no effect":
                out["wrong first"].append(g)
        for k, g in sel["pairs"].items():
            if g["score_gain_over_first"] <= 0 or not _first_ok(g["vs_none"], (0.0, 0.0)):
                continue  # never a contender
            if kind in ("pair", "small second") and set(k.split("+")) == truth:
                out["right pair"].append(g)
            elif kind in ("single", "outside"):
                out["wrong pair" if kind == "single" else "outside pair"].append(g)
    return out


def _gain_lines(rows: list[dict]) -> list[str]:
    """The gains of the right answer and of the wrong ones, per class of case (min, median, max)."""
    ev = _evidence_of(rows)
    lines = ["| evidence | models | BIC gain | held-out chi^2 gain | held-out NRMSD / nominal's (singles) or "
             "share of what the first leaves removed, % (pairs) |", "|---|---|---|---|---|"]
    names = {"right first": "the true single over `none` (single-effect cases)",
             "wrong first": "any single over `none` on cases without physics (nominal legs, noisy sensors)",
             "right pair": "the true pair over each of its singles (pair and small-second cases)",
             "wrong pair": "a pair on single-effect cases (those that beat the single's score and pass over `none`)",
             "outside pair": "a pair on torques outside the vocabulary (the same contenders)"}
    for key, name in names.items():
        gs = ev[key]
        removed = (_spread([g["removed_pct"] for g in gs]) if "pair" in key
                   else _spread([g["heldout_ratio"] for g in gs], "{:.2f}"))
        lines.append(f"| {name} | {len(gs)} | {_spread([g['bic_gain'] for g in gs])} | "
                     f"{_spread([g['heldout_gain'] for g in gs])} | {removed} |")
    return lines


def markdown(rows: list[dict], command: str) -> str:
    t = (f"first effect over `none`: BIC gain > {core.FIRST_BIC_GAIN:g}, held-out chi^2 gain > "
         f"{core.FIRST_HELDOUT_GAIN:g}, held-out NRMSD <= {1 - core.HELDOUT_FALL:.2f} x the nominal's; a pair over "
         f"each of its singles: BIC gain > {core.PAIR_BIC_GAIN:g}, held-out chi^2 gain > {core.PAIR_HELDOUT_GAIN:g} "
         f"(and over `none` as a first effect), removing >= {core.PAIR_MIN_REMOVED_PCT:g} % of what the first leaves "
         "above the noise")
    return "\n".join([
        "# Calibration of the diagnosis' evidence thresholds", "",
        f"Made by `{command}` from {len(rows)} benchmark cases. "
        "Gains in chi^2 units of the white noise variance (coloured-noise recordings: of the slow variance, when "
        "the diagnosis judged them so).", "",
        f"Thresholds in use (`fes_gym/diagnose/core.py`): {t}.", "",
        "## Gains of right and wrong answers", "",
        "Each cell: min, median, max over the models of that class.", "", *_gain_lines(rows), "",
        "## Every case decided again under other thresholds", "",
        "Both steps take the same BIC and held-out thresholds here; the 10 % held-out fall against the nominal "
        "model stays in every row; the removed share is varied with the other thresholds as in use. `none` cases: "
        "physics named (a sensor offset or drift named on a nominal leg is counted in part 1's own figures).", "",
        *_grid_lines(rows), ""])


def _main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog="python -m lab.diagnose.calibration")
    ap.add_argument("benchmark", type=Path, nargs="+",
                    help="benchmark JSON files (python -m lab.diagnose.benchmark)")
    ap.add_argument("--out", type=Path, required=True, help="the Markdown report to write")
    args = ap.parse_args(argv)
    rows = read_rows(args.benchmark)
    command = "python -m lab.diagnose.calibration " + " ".join(map(str, args.benchmark)) + f" --out {args.out}"
    with Outputs(inputs=args.benchmark) as outputs:
        outputs.file(args.out, "--out").write_text(markdown(rows, command), encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(_main, argv, prog="python -m lab.diagnose.calibration")


if __name__ == "__main__":
    raise SystemExit(main())
