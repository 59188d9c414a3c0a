"""The measured noise floor on generated recordings with coloured sensor noise (issue 32 item 5).

Command line::

    python -m lab.diagnose.floor_check [--cases 10] [--out results/diagnosis/floor_check.md]

Each case: one of the five legs, 40 s of three 4 s quadriceps ramps to 350 us each followed by an 8 s rest, white
sensor noise of 0.2 deg plus slow (AR(1), 1 s) noise of 0.2, 0.4 or 0.8 deg, and either no effect or a concealed
capacity shift (x0.7): the model is right apart from what the diagnosis should name. Reported per case: the floor
the diagnosis measured against the noise's true RMS, the corrected held-out NRMSD against the floor's (target
<= 1.5), whether it was judged unexplained (it should not be), and the effect named.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fes_gym import load_subject
from fes_gym.cli.common import write_text_atomic
from fes_gym.diagnose import diagnose
from fes_gym.diagnose.generator import FS_HZ, make_case
from fes_gym.subjects import SUBJECTS

DURATION_S = 40.0
SLOW_NOISE_DEG = (0.2, 0.4, 0.8)
WHITE_NOISE_DEG = 0.2
CAPACITY = {"effect": "force_capacity_shift", "form": "fcm_and_kcm", "fcm_factor": 0.7}


def protocol() -> np.ndarray:
    t = np.arange(int(DURATION_S * FS_HZ) + 1) / FS_HZ
    pw = np.zeros_like(t)
    for start_s in (4.0, 16.0, 28.0):
        on = (t >= start_s) & (t < start_s + 4.0)
        pw[on] = 350.0 * np.minimum(1.0, t[on] - start_s)
    return pw


def run_case(k: int) -> dict:
    legs = list(SUBJECTS)
    leg = load_subject(legs[k % len(legs)])
    slow_deg = SLOW_NOISE_DEG[k % len(SLOW_NOISE_DEG)]
    effects = [CAPACITY] if k % 2 else []
    case = make_case(np.random.default_rng(5000 + k), leg, effects, DURATION_S, noise_deg=WHITE_NOISE_DEG,
                     pw_q_us=protocol(), coloured_deg=slow_deg)
    d = diagnose(leg, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
    f = d.fit
    truth = effects[0]["effect"] if effects else "none"
    return {"case": k, "leg": leg.name, "slow_noise_deg": slow_deg, "truth": truth, "named": d.effect,
            "true_noise_rms_deg": round(case.truth["noise_rms_deg"], 4),
            "floor_deg": f["noise_floor_deg"], "band_floor_deg": f["noise_floor_band_deg"],
            "heldout_ratio": round(f["heldout_corrected_nrmsd_pct"] / f["heldout_noise_floor_nrmsd_pct"], 3),
            "unexplained": d.unexplained}


def markdown(rows: list[dict], command: str) -> str:
    ratio = np.array([r["heldout_ratio"] for r in rows])
    floor = np.array([r["floor_deg"] / r["true_noise_rms_deg"] for r in rows])
    band = np.array([r["band_floor_deg"] / r["true_noise_rms_deg"] for r in rows])
    lines = ["# The measured noise floor under coloured sensor noise", "", f"Made by `{command}` "
             "(`lab/diagnose/floor_check.py`: the protocol and noise of each case).", "",
             f"- held-out corrected NRMSD / measured floor: median {np.median(ratio):.2f}, max {ratio.max():.2f}; "
             f"<= 1.5 on {int((ratio <= 1.5).sum())} of {len(rows)} (target: all)",
             f"- measured floor / the noise's true RMS: median {np.median(floor):.2f}, range {floor.min():.2f}-"
             f"{floor.max():.2f} (the high-band estimate alone: median {np.median(band):.2f})",
             f"- judged unexplained: {sum(r['unexplained'] for r in rows)} of {len(rows)} (target: none)",
             f"- the right effect named: {sum(r['named'] == r['truth'] for r in rows)} of {len(rows)}", "",
             "| case | leg | slow noise (deg) | truth | named | true RMS | floor | band floor | held-out / floor | "
             "unexplained |", "|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['case']} | {r['leg']} | {r['slow_noise_deg']:g} | {r['truth']} | {r['named']} | "
              f"{r['true_noise_rms_deg']:.3f} | {r['floor_deg']:.3f} | {r['band_floor_deg']:.3f} | "
              f"{r['heldout_ratio']:.2f} | {'yes' if r['unexplained'] else 'no'} |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lab.diagnose.floor_check", description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10)
    ap.add_argument("--out", type=Path, default=Path("results/diagnosis/floor_check.md"))
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = [run_case(k) for k in range(max(1, args.cases))]
    command = " ".join(["python -m lab.diagnose.floor_check", *(sys.argv[1:] if argv is None else argv)])
    write_text_atomic(args.out, markdown(rows, command))
    print(f"wrote {args.out} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
