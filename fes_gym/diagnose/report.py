"""diagnosis.json, diagnosis.md and diagnosis.png, written together or not at all."""

from __future__ import annotations

from pathlib import Path

from fes_gym.diagnose.effects import PHYSICS
from fes_gym.diagnose.figures import diagnosis_figure
from fes_gym.diagnose.results import Diagnosis, FoundEffect
from fes_gym.diagnose.signals import BAND_HZ_FRAC
from fes_gym.io import json_text

OUTPUT_NAMES = ("diagnosis.json", "diagnosis.md", "diagnosis.png")


def _label(e: FoundEffect) -> str:
    """An effect with its muscle, or marked as the sensor's."""
    return e.effect + (f" ({e.muscle})" if e.muscle else "") + (f" [{e.kind}]" if e.kind != PHYSICS else "")


def paragraph(d: Diagnosis) -> str:
    """The finding as one paragraph (what the CLI prints)."""
    f = d.fit
    named = ", ".join(f"{_label(e)} ({e.explained_pct:.0f} % of the mismatch)" if e.effect != "none" else "none"
                      for e in d.effects)
    return (f"{d.subject}: {d.effect}. {d.explanation} Effects found: {named}. NRMSD nominal -> corrected: "
            f"{f['nominal_nrmsd_pct']:.2f} % -> {f['corrected_nrmsd_pct']:.2f} % on the fitted part, "
            f"{f['heldout_nominal_nrmsd_pct']:.2f} % -> {f['heldout_corrected_nrmsd_pct']:.2f} % on the held-out "
            f"part (noise floor {f['noise_floor_deg']:.2f} deg = {f['heldout_noise_floor_nrmsd_pct']:.2f} %); "
            f"{len(d.windows)} window(s) above the noise; unexplained structure: {'yes' if d.unexplained else 'no'}.")


def _discovered_lines(d: Diagnosis) -> list[str]:
    """The discovered torque (SPEC §6 ``discovered``): its formula, coefficients and how it predicts."""
    if d.discovered is None:
        return []
    j = d.discovered.to_json()
    return ["", f"Discovered missing torque (N m, positive toward flexion): `{j['formula']}`, added to "
            f"{' + '.join(j['with_effects']) or 'the nominal model'}; NRMSD {j['fit_nrmsd_pct']:.3f} % fitted, "
            f"{j['heldout_nrmsd_pct']:.3f} % held out.", "", "| term | coefficient | 95 % interval |", "|---|---|---|",
            *[f"| `{k}` | {v:.4g} | {lo:.4g} .. {hi:.4g} |" for k, (v, lo, hi) in j["coefficients"].items()]]


def markdown(d: Diagnosis, recording: str) -> str:
    f = d.fit
    lines = [
        f"# Diagnosis of `{recording}`", "",
        f"Leg **{d.subject}** (quadriceps Fcm: {d.fcm}). Finding: **{d.effect}**"
        + (" (structure above the noise remains)" if d.unexplained else "") + ".", "",
        d.explanation, "",
        "## Evidence", "",
        f"- Noise floor estimated from the residual's {BAND_HZ_FRAC[0] * d.noise.fs_hz:.0f}-"
        f"{BAND_HZ_FRAC[1] * d.noise.fs_hz:.0f} Hz "
        f"band: {f['noise_floor_deg']:.3f} deg RMS.",
        f"- Anti-noise filter, read from the shape of the noise spectrum (12-34 Hz): {f['measurement_filter']}"
        + (f" (lags the angle by {f['measurement_filter_lag_ms']:.1f} ms)" if f["measurement_filter_lag_ms"] else "")
        + f"; measurement lag fitted with the final model: {f['measurement_lag_ms']:.1f} ms.",
        f"- Residual of the nominal model: {d.signature_text.removeprefix('Signature: ')}",
        f"- {len(d.windows)} window(s) where the smoothed residual stands above the noise: "
        + (", ".join(f"{a:.2f}-{b:.2f} s" for a, b in d.windows[:12]) + (" ..." if len(d.windows) > 12 else "")
           if d.windows else "none") + ".",
        f"- Fitted on the first {100 * (1 - d.heldout_fraction):.0f} % "
        f"(to {d.t_s[d.n_fit]:.1f} s), held out after.", "",
        "| NRMSD (%) | nominal | corrected | noise floor |", "|---|---|---|---|",
        f"| fitted part | {f['nominal_nrmsd_pct']:.3f} | {f['corrected_nrmsd_pct']:.3f} | "
        f"{f['noise_floor_nrmsd_pct']:.3f} |",
        f"| held-out part | {f['heldout_nominal_nrmsd_pct']:.3f} | {f['heldout_corrected_nrmsd_pct']:.3f} | "
        f"{f['heldout_noise_floor_nrmsd_pct']:.3f} |",
        *_discovered_lines(d),
        "",
        "## Effects found", "",
        "| effect | explained (% of mismatch) | parameters |", "|---|---|---|",
    ]
    for e in d.effects:
        lines.append(f"| {_label(e)} | {e.explained_pct:.1f} | "
                     + ", ".join(f"{k} = {v:g}" for k, v in e.parameters.items()) + " |")
    lines += ["", "## Candidates", "",
              "Score: criterion gain over `none` (BIC on the fitted part plus chi-square of the held-out "
              "prediction, in units of the noise variance); higher is better.", "",
              "| candidate | score | held-out NRMSD (%) | fitted NRMSD (%) |", "|---|---|---|---|"]
    for c in d.candidates:
        lines.append(f"| {c.effect} | {c.score:.1f} | {c.nrmsd_pct:.3f} | {c.fit_nrmsd_pct:.3f} |")
    return "\n".join(lines) + "\n"


def write_outputs(d: Diagnosis, paths: dict[str, Path], recording: str) -> None:
    """Render the three files into ``paths`` (name in ``OUTPUT_NAMES`` -> where to write it: the temporary
    files of a ``fes_gym.cli.common.Outputs``, which moves them into place together or removes them)."""
    Path(paths["diagnosis.json"]).write_text(json_text(d.to_json()), encoding="utf-8")
    Path(paths["diagnosis.md"]).write_text(markdown(d, recording), encoding="utf-8")
    with open(paths["diagnosis.png"], "wb") as fh:
        diagnosis_figure(d, fh)
