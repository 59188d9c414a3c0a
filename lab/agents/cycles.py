"""Where a controller's error on the repetitive task comes from: per leg and per 8 s cycle, the RMS and the
mean (signed) tracking error, the RMS of its slow part, the largest PW, the RMS of the PW's change from one control
step to the next and the quadriceps fitness at the cycle's end.

    python -m lab.agents.cycles MODEL.zip [MODEL.zip ...] [--subjects S6L S7L ...] [--patterns DIR]
    python -m lab.agents.cycles oracle      (the open-loop oracle's own errors)

Each NRMSD is also given as a ratio to the oracle's (the committed pattern of ``--patterns``), and over
several models the ratio's IQM per leg (the mean of the middle half, as ``rliable`` computes it).

A mean error that stays put from cycle to cycle, with a sign that depends on the leg, is a gain the policy
does not know (a weak leg is under-stimulated, a sensitive one over-stimulated); one that grows as the fitness
falls is fatigue the policy does not compensate. A slow RMS (the error averaged over 0.45 s first) near the RMS
is a tracking error that lasts, not ripple from a jittery PW; the PW's step-to-step change tells a smooth
pattern from a chattering one. Runs one deterministic episode per leg, fatigue on,
Fcm first-identified (the evaluation's ``repetitive_fatigue_<leg>`` scenarios).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from agents.base import Policy, rollout
from fes_gym.cli.common import ArgumentParser, UsageError, run
from fes_gym.criteria import REPETITIVE_CYCLE_S, REPETITIVE_CYCLES
from fes_gym.subjects import SUBJECTS

ROOT = Path(__file__).resolve().parents[2]  # the repository
SLOW_WINDOW_STEPS = 9  # 0.45 s at the 20 Hz control grid: the error's slow part, its step-to-step ripple averaged out


def cycle_errors(policy: Policy, subject: str) -> dict:
    """The policy's episode on ``subject`` (repetitive, fatigue on): NRMSD (%) and, per cycle, RMS and mean
    error (deg, measured minus reference), RMS of the error's centred 0.45 s moving average, largest PW (us), RMS
    of the PW's change into each control step (us) and quadriceps fitness at the cycle's end."""
    import gymnasium as gym

    env = gym.make("fes_gym:KneeFES-v0", task="repetitive", muscles="quadriceps", fcm="first", fatigue=True,
                   subject=subject)
    metrics, tr = rollout(env, policy)
    error = tr["theta_deg"] - tr["ref_deg"]
    n = SLOW_WINDOW_STEPS
    # edge samples repeated, so the average at the episode's ends is over real samples only
    slow = np.convolve(np.pad(error, n // 2, mode="edge"), np.ones(n) / n, mode="valid")
    pw_step_us = np.diff(tr["pw_q_us"], prepend=tr["pw_q_us"][0])  # change into each step, 0 into the first
    rows = []
    for c in range(REPETITIVE_CYCLES):
        inside = (tr["t_s"] > c * REPETITIVE_CYCLE_S) & (tr["t_s"] <= (c + 1) * REPETITIVE_CYCLE_S)
        rows.append({"rms_deg": float(np.sqrt(np.mean(error[inside] ** 2))), "mean_deg": float(error[inside].mean()),
                     "slow_rms_deg": float(np.sqrt(np.mean(slow[inside] ** 2))),
                     "max_pw_us": float(tr["pw_q_us"][inside].max()),
                     "pw_step_rms_us": float(np.sqrt(np.mean(pw_step_us[inside] ** 2))),
                     "fitness_end": float(tr["mu_q"][inside][-1])})
    return {"nrmsd_pct": float(metrics["nrmsd_pct"]), "cycles": rows}


def format_cycles(subject: str, found: dict) -> str:
    """One line per leg: NRMSD, then the cycles' RMS | mean error | slow RMS | largest PW | PW step RMS | fitness at
    the end."""
    def each(key: str, fmt: str) -> str:
        return " ".join(format(row[key], fmt) for row in found["cycles"])

    return (f"{subject:>5}  NRMSD {found['nrmsd_pct']:5.2f} %  rms error {each('rms_deg', '.2f')} deg  "
            f"mean error {each('mean_deg', '+.2f')} deg  slow rms {each('slow_rms_deg', '.2f')} deg  "
            f"max PW {each('max_pw_us', '.0f')} us  PW step rms {each('pw_step_rms_us', '.0f')} us  "
            f"fitness {each('fitness_end', '.2f')}")


def oracle_of(patterns: Path, subject: str) -> Policy:
    """The open-loop oracle: the committed reduced-system pattern of ``subject`` (no fatigue in its plan)."""
    from agents.oracle import OracleReplay
    from lab.agents.evaluation import Unavailable, find_pattern

    try:
        return OracleReplay.from_protocol(find_pattern(patterns, subject, "reduced", "first"))
    except Unavailable as exc:
        raise UsageError(f"--patterns {patterns}: {exc}") from None


def _load(model: Path) -> Policy:
    if not model.is_file():
        raise UsageError(f"no such model file {model}")
    from agents.sb3 import SB3Policy

    return SB3Policy(model)


def _main(argv: list[str] | None) -> int:
    from lab.agents.aggregate import iqm

    p = ArgumentParser(prog="python -m lab.agents.cycles", description=__doc__.split("\n\n")[0])
    p.add_argument("models", type=Path, nargs="+", metavar="MODEL",
                   help="trained models (zip, each with its JSON config beside it), or 'oracle'")
    p.add_argument("--subjects", nargs="+", default=list(SUBJECTS), choices=list(SUBJECTS), metavar="LEG")
    p.add_argument("--patterns", type=Path, default=ROOT / "results" / "synthesis" / "patterns",
                   help="folder of the synthesised patterns the oracle replays")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    policies = [(m, None if str(m) == "oracle" else _load(m)) for m in args.models]  # all checked before any run
    oracle = {s: cycle_errors(oracle_of(args.patterns, s), s) for s in args.subjects}
    ratios: dict[str, list[float]] = {s: [] for s in args.subjects}
    for model, policy in policies:
        print(f"{model}: per 8 s cycle (1 2 3), error = measured - reference")
        for subject in args.subjects:
            found = oracle[subject] if policy is None else cycle_errors(policy, subject)
            ratios[subject].append(found["nrmsd_pct"] / oracle[subject]["nrmsd_pct"])
            print(f"{format_cycles(subject, found)}  ({ratios[subject][-1]:.2f} x the oracle's NRMSD)")
    if len(policies) > 1:
        print("NRMSD / the oracle's, IQM over the models: "
              + "  ".join(f"{s} {iqm(r):.2f}" for s, r in ratios.items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line; bad arguments: one line on stderr, exit code 2."""
    return run(_main, argv, prog="python -m lab.agents.cycles")


if __name__ == "__main__":
    sys.exit(main())
