"""What identification writes: the leg file, identify.json, a figure per recording, and the command line."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from fes_gym.cli.common import ArgumentParser, Outputs, UsageError, same_file, write_text_atomic
from fes_gym.identify.fit import (
    as_recording,
    identify,
)
from fes_gym.identify.result import IdentifyError, IdentifyResult
from fes_gym.io import (
    Protocol,
    json_text,
)
from fes_gym.model import LegParams
from fes_gym.model.muscles import MUSCLE_MODELS
from fes_gym.plotting import save_figure
from fes_gym.subjects import SUBJECTS, SubjectError, check_leg_name, leg_from_text, leg_text, load_subject


def leg_toml(leg: LegParams) -> str:
    """A SPEC 3 leg file holding every value of ``leg`` explicitly (``subjects.leg_text``; PW_min the one the loader
    derives from the fitted curve); IdentifyError where the loader would refuse it (e.g. a half point so high that
    PW_min passes PW_max)."""
    text = leg_text(replace(leg, pw_min_us=None), comments=[
        f"Leg {leg.name}, every value explicit. What was fitted, with its interval: identify.json.",
        "Values not fitted are the template's (SPEC 3 plausible values unless the template says otherwise)."])
    try:  # what identify writes it can load: a leg the loader refuses is never written
        leg_from_text(text, f"identified leg {leg.name}")
    except SubjectError as exc:
        raise IdentifyError(f"{exc}: the fit leaves no leg file the tools can load, so none is written") from None
    return text


def write_leg_toml(result: IdentifyResult | LegParams, path: str | Path) -> Path:
    """Write the identified leg as a SPEC 3 file, atomically; ``load_subject(path)`` reads it back."""
    leg = result.leg if isinstance(result, IdentifyResult) else result
    return write_text_atomic(Path(path), leg_toml(leg))


def identify_json(result: IdentifyResult) -> str:
    return json_text(result.to_json(), indent=2)


def write_identify_json(result: IdentifyResult, path: str | Path) -> Path:
    """Write SPEC 7's ``identify.json``, atomically."""
    return write_text_atomic(path, identify_json(result))


def figure_png(result: IdentifyResult, index: int, rec: Protocol) -> bytes:
    """Measured vs identified angle of one recording, the residual below, as PNG bytes."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = result.model_deg[index]
    name = list(result.per_recording_nrmsd_pct)[index]
    fig, (ax, ax_res, ax_pw) = plt.subplots(3, 1, figsize=(10, 7), sharex=True,
                                            gridspec_kw={"height_ratios": [3, 1.2, 1.2]})
    ax.plot(rec.t_s, rec.knee_angle_deg, color="k", lw=1.0, label="measured")
    ax.plot(rec.t_s, model, color="C0", lw=1.0, label="identified model")
    ax.set_ylabel("knee angle (deg)\n0 = full extension")
    ax.invert_yaxis()
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{name}: NRMSD {result.per_recording_nrmsd_pct[name]:.2f} % (Eq. 19, over the measured range)")
    ax_res.plot(rec.t_s, rec.knee_angle_deg - model, color="C3", lw=0.8)
    ax_res.axhline(0.0, color="0.6", lw=0.5)
    ax_res.set_ylabel("measured -\nmodel (deg)")
    ax_pw.plot(rec.t_s, rec.pw_q_us, color="C1", lw=0.8, label="quadriceps")
    ax_pw.plot(rec.t_s, rec.pw_h_us, color="C2", lw=0.8, label="hamstrings")
    ax_pw.set_ylabel("PW (us,\nas recorded)")
    ax_pw.set_xlabel("time (s)")
    ax_pw.legend(loc="best", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    save_figure(fig, buf, dpi=100)
    plt.close(fig)
    return buf.getvalue()


def main(argv=None) -> int:
    parser = ArgumentParser(prog="python -m fes_gym.identify",
                            description="Fit a leg to recordings (SPEC 5 CSV with knee_angle_deg) by least squares "
                                        "on the fast simulator; write the leg file and identify.json (SPEC 7).")
    parser.add_argument("recordings", nargs="+", help="SPEC 5 recordings (PW up to 1000 us taken as recorded)")
    parser.add_argument("--template", default="S6L", help=f"leg to start from ({', '.join(SUBJECTS)} or a .toml file)")
    parser.add_argument("--out", required=True, help="leg file to write (.toml)")
    parser.add_argument("--name", help="the identified leg's name (default: the --out file's stem)")
    parser.add_argument("--muscle-model", choices=tuple(MUSCLE_MODELS),
                        help="the muscles' model to fit (default: the template's own)")
    parser.add_argument("--report", help="folder for identify.json and a figure per recording (default: "
                                         "identify.json beside --out)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.suffix != ".toml":
        raise UsageError(f"--out {args.out!r}: a leg file must end in .toml")
    check_leg_name("--name" if args.name else f"--out {out} (the leg's name)", args.name or out.stem)
    report = Path(args.report) if args.report else None
    for k, path in enumerate(args.recordings):  # twice, it weighed double in the fit, silently
        first = next((p for p in args.recordings[:k] if same_file(p, path)), None)
        if first is not None:
            raise UsageError(f"{path}: the recording {first} given twice")
    recs = [as_recording(p) for p in args.recordings]
    load_subject(args.template)  # a bad template fails before the fit
    inputs = [*args.recordings, args.template if args.template.endswith(".toml") else None]
    with Outputs(inputs) as outputs:
        leg_tmp = outputs.file(out, "--out")
        json_path = (outputs.folder(report, "--report") if report else out.parent) / "identify.json"
        json_tmp = outputs.file(json_path, "--report" if report else "--out (identify.json beside it)")
        figure_tmps = [outputs.file(report / f"fit_{k + 1}_{Path(r.path).stem}.png", "--report")
                       for k, r in enumerate(recs)] if report else []
        res = identify(recs, args.template, name=args.name or out.stem, muscle_model=args.muscle_model,
                       progress=lambda line: print(f"identify: {line}", file=sys.stderr, flush=True))
        leg_tmp.write_text(leg_toml(res.leg), encoding="utf-8")
        json_tmp.write_text(identify_json(res), encoding="utf-8")
        for k, (tmp, r) in enumerate(zip(figure_tmps, recs)):
            tmp.write_bytes(figure_png(res, k, r))
    for line in res.warnings:
        print(f"identify: warning: {line}", file=sys.stderr)
    print(f"{out}: leg {res.leg.name}, NRMSD {res.nrmsd_pct:.2f} % over {len(recs)} recording(s) "
          f"({', '.join(f'{k} {v:.2f} %' for k, v in res.per_recording_nrmsd_pct.items())}); "
          f"{len(res.ci95)} parameters fitted, {len(res.fixed)} held; {json_path}")
    return 0
