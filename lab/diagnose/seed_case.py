"""python -m lab.diagnose.seed_case — the seed's own case (Sect. 3.2.2, Table 2).

Each leg's validation-day ("updated") quadriceps is recorded under a repetitive protocol like the
seed's reduced-system task, with sensor noise and the seed's filter, and diagnosed against the
first-identified model. The diagnosis should answer force_capacity_shift (none for S6L, whose Fcm did
not change) and recover the updated Fcm. Subject 9's right leg also gets the fatigue the seed saw at
the end of its session. Writes results/diagnosis/seed_case.md and the S9R diagnosis files.
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

from fes_gym.cli.common import Outputs
from fes_gym.diagnose.core import diagnose
from fes_gym.diagnose.generator import FS_HZ, draw_effect, make_case, write_case
from fes_gym.diagnose.report import OUTPUT_NAMES, write_outputs
from fes_gym.io import read_protocol
from fes_gym.subjects import SUBJECTS, TABLE2_NRMSD_PCT, load_subject

OUT = Path("results/diagnosis")
DURATION_S = 30.0
NOISE_DEG = 0.3


def repetitive_protocol(pw_hold_us: float = 330.0) -> np.ndarray:
    """3 cycles of 8 s (1 s rest, 3 s ramp up from 150 us, 2 s hold, 2 s ramp down), then rest."""
    t = np.arange(int(round(DURATION_S * FS_HZ)) + 1) / FS_HZ
    tc = np.mod(t, 8.0)
    up = 150.0 + (pw_hold_us - 150.0) * np.clip((tc - 1.0) / 3.0, 0.0, 1.0)
    down = pw_hold_us - (pw_hold_us - 150.0) * np.clip((tc - 6.0) / 2.0, 0.0, 1.0)
    pw = np.where(tc < 1.0, 0.0, np.where(tc < 6.0, up, down))
    return np.round(np.where(t < 24.0, pw, 0.0))


def _updated_legs(pw: np.ndarray) -> list[tuple]:
    """Each leg's validation-day (updated) recording diagnosed against its first-identified model."""
    rows = []
    for k, name in enumerate(SUBJECTS):
        first = load_subject(name, "first")
        updated = load_subject(name, "updated")
        rng = np.random.default_rng(500 + k)
        case = make_case(rng, updated, [], DURATION_S, noise_deg=NOISE_DEG, pw_q_us=pw)
        d = diagnose(first, case.t_s, case.pw_q_us, case.pw_h_us, case.measured_deg)
        shift = next((e.parameters for e in d.effects if e.effect == "force_capacity_shift"), None)
        fcm = shift["fcm_n"] if shift else first.quadriceps.fcm_n
        rows.append((name, first.quadriceps.fcm_n, updated.quadriceps.fcm_n, d, fcm))
    return rows


def main() -> int:
    numba.set_num_threads(1)
    pw = repetitive_protocol()
    rows = _updated_legs(pw)
    # subject 9 right: the session shift and then fatigue at the end (Sect. 4)
    first = load_subject("S9R", "first")
    updated = load_subject("S9R", "updated")
    rng = np.random.default_rng(599)
    fat = draw_effect(rng, "fatigue", "spec")
    case = make_case(rng, updated, [fat], DURATION_S, noise_deg=NOISE_DEG, pw_q_us=pw)
    case_dir = OUT / "seed_case_S9R"
    case_dir.mkdir(parents=True, exist_ok=True)
    write_case(case, case_dir / "recording.csv", case_dir / "truth.json")
    rec = read_protocol(case_dir / "recording.csv")
    d9 = diagnose(first, rec.t_s, rec.pw_q_us, rec.pw_h_us, rec.knee_angle_deg)
    with Outputs() as outputs:
        write_outputs(d9, {name: outputs.file(case_dir / name, name) for name in OUTPUT_NAMES},
                      str(case_dir / "recording.csv"))

    lines = [
        "# The seed's own case: updated legs diagnosed against the first-identified model", "",
        "Made by `python -m lab.diagnose.seed_case`. Each recording: the leg with its *updated* Fcm "
        f"(seed Table 2) under a {DURATION_S:.0f} s repetitive quadriceps protocol (3 cycles of 8 s: 1 s rest, "
        "3 s ramp 150-330 us, 2 s hold, 2 s ramp down), sensor noise 0.3 deg, 100 Hz, 4th-order 30 Hz "
        "Butterworth; diagnosed with `--fcm first`. The seed's NRMSD is of the measured angle against the "
        "reference trajectory, ours of the model against the recording: the columns are side by side, "
        "not equal quantities. All non-Fcm parameters are SPEC 3's plausible values.", "",
        "| leg | Fcm first (N) | Fcm updated, Table 2 (N) | effect found | Fcm recovered (N) | error | "
        "held-out NRMSD nominal -> corrected (%) | Table 2 NRMSD first -> updated (%) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, f1, f2, d, fcm in rows:
        f = d.fit
        lines.append(f"| {name} | {f1:.0f} | {f2:.0f} | {d.effect} | {fcm:.1f} | {100 * abs(fcm - f2) / f2:.1f} % | "
                     f"{f['heldout_nominal_nrmsd_pct']:.2f} -> {f['heldout_corrected_nrmsd_pct']:.2f} | "
                     f"{TABLE2_NRMSD_PCT[name][0]} -> {TABLE2_NRMSD_PCT[name][1]} |")
    nom = [d.fit["heldout_nominal_nrmsd_pct"] for *_, d, _ in rows]
    cor = [d.fit["heldout_corrected_nrmsd_pct"] for *_, d, _ in rows]
    lines.append(f"| mean | | | | | | {np.mean(nom):.2f} -> {np.mean(cor):.2f} | 31.42 -> 13.96 (seed, Sect. 3.2.2) |")
    found = ", ".join(f"{e.effect} ({e.explained_pct:.1f} %)" for e in d9.effects)
    shift9 = next((e.parameters for e in d9.effects if e.effect == "force_capacity_shift"), {})
    fat9 = next((e.parameters for e in d9.effects if e.effect == "fatigue"), {})
    lines += ["", "## S9R with fatigue at the end of the session", "",
              f"Truth: updated Fcm {updated.quadriceps.fcm_n:.0f} N and SPEC fatigue (T_fat {fat['t_fat_s']:.0f} s, "
              f"mu_min {fat['mu_min']:.2f}, T_rec {fat['t_rec_s']:.0f} s; capacity "
              f"{100 * case.truth['capacity_end']:.0f} % "
              f"at the end). Found: {found}; Fcm {shift9.get('fcm_n', float('nan')):.1f} N, capacity at the end "
              f"{fat9.get('capacity_end_pct', float('nan')):.0f} %. Files: `seed_case_S9R/` (recording.csv, "
              "truth.json, diagnosis.json/.md/.png).", "", d9.explanation, ""]
    (OUT / "seed_case.md").write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
