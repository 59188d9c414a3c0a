"""Synthesise an optimal stimulation pattern and write it as a SPEC 5 protocol.

Command line::

    python -m fes_gym.synthesize --strategy {1,2,3,reduced} --subject S6L [--weighting 2] [--fcm first]
        --out PATTERN.csv [--plot P.png]

The pattern replays with ``python -m fes_gym.simulate PATTERN.csv --out SIM.csv``. Bad input: one
line on stderr, exit 2. A solve that fails, or whose replay tracks its reference with NRMSD above
``MAX_TRACKING_NRMSD_PCT``: one line, exit 1, and nothing written.
"""

from __future__ import annotations

import sys

from fes_gym.cli.common import IMAGE_SUFFIXES, ArgumentParser, Outputs, UsageError, add_leg_options, run
from fes_gym.plotting import plot_simulation
from fes_gym.subjects import load_subject
from fes_gym.synthesis import (
    STRATEGIES,
    WEIGHTED_STRATEGIES,
    WEIGHTINGS,
    SynthesisFailed,
    pattern_criteria,
    replay,
    write_pattern,
)
from fes_gym.synthesis.runtime import single_threaded

PROG = "python -m fes_gym.synthesize"
MAX_TRACKING_NRMSD_PCT = 5.0  # a replayed pattern further than this from its reference (Eq. 19) is a failed solve
# (plausible value: the solves that succeed on the five legs track within 1.2 %, results/synthesis/)


def main(argv=None) -> int:
    parser = ArgumentParser(prog=PROG,
                            description="Optimal FES pattern synthesis (Benoussaad et al. 2015, Sects. 2.2-2.3).")
    parser.add_argument("--strategy", required=True, choices=("1", "2", "3", "reduced"),
                        help="1: track the quintic (Eq. 11); 2: track the Eq. 12-optimal trajectory; "
                             "3: least effort under Eq. 14; reduced: quadriceps only on the repetitive task (Eq. 18)")
    add_leg_options(parser)
    parser.add_argument("--weighting", type=int, choices=sorted(WEIGHTINGS), default=None,
                        help="Eq. 11 weights: 1 = w_q = w_h = w_err = 1 (default), 2 = w_q = w_h = 10")
    parser.add_argument("--out", required=True, help="output SPEC 5 CSV (written only if the solve succeeds)")
    parser.add_argument("--plot", help="also save a PNG of the replayed pattern here")
    args = parser.parse_args(argv)
    with Outputs(inputs=[args.subject if str(args.subject).endswith(".toml") else None]) as out:
        return _main(args, out.file(args.out, "--out"), out.file(args.plot, "--plot", IMAGE_SUFFIXES) if args.plot
                     else None)


def _main(args, out_tmp, plot_tmp) -> int:
    """Solve, check, then write into the reserved temporary files (moved into place by ``main``'s Outputs)."""
    if args.weighting is not None and args.strategy not in WEIGHTED_STRATEGIES:
        raise UsageError("--weighting applies to strategies 1, 2 and reduced (strategy 3 has no tracking term)")
    leg = load_subject(args.subject, args.fcm)
    with single_threaded():  # small linear algebra: threads only contend (fes_gym.synthesis.runtime)
        result = STRATEGIES[args.strategy](leg, args.weighting or 1)
    if not result.success:
        raise SynthesisFailed(f"synthesis failed: {result.message}; nothing written")
    sim = replay(leg, result)
    crit = pattern_criteria(sim, result.reference_deg)
    if crit.get("nrmsd_pct", 0.0) > MAX_TRACKING_NRMSD_PCT:
        raise SynthesisFailed(f"synthesis failed: {result.strategy} for {leg.name} (quadriceps Fcm "
                              f"{leg.quadriceps.fcm_n:g} N) tracks its reference with NRMSD {crit['nrmsd_pct']:.2f} %, "
                              f"above the {MAX_TRACKING_NRMSD_PCT:g} % accepted: the leg cannot follow it; "
                              "nothing written")
    write_pattern(out_tmp, result, leg)
    if args.plot:
        plot_simulation(sim, plot_tmp, reference_deg=result.reference_deg,
                        title=f"{leg.name}: {result.strategy} (Fcm {leg.fcm}, {leg.quadriceps.fcm_n:g} N), replayed, "
                              "fatigue off")
    print(f"{args.out}: {result.strategy} for {leg.name}, {len(result.pw_q_us)} samples of {result.sample_s:g} s, "
          f"solved in {result.solve_time_s:.2f} s ({result.n_rollout_batches} rollout batches)")
    print("  " + ", ".join(f"{k} = {v:.4g}" for k, v in crit.items()))
    return 0


if __name__ == "__main__":
    sys.exit(run(main, prog=PROG))
