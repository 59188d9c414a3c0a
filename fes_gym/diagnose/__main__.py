"""python -m fes_gym.diagnose RECORDING.csv --subject S6L [--fcm first] --out DIR"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fes_gym.cli.common import ArgumentParser, Outputs, fcm_arg, metadata_fcm, metadata_frequency, run
from fes_gym.io import ProtocolError, read_protocol
from fes_gym.subjects import SUBJECTS, load_subject

PROG = "python -m fes_gym.diagnose"


def _parser() -> ArgumentParser:
    ap = ArgumentParser(prog=PROG,
                        description="Locate and name the physics a recording shows beyond the nominal model (SPEC 6).")
    ap.add_argument("recording", help="SPEC 5 CSV with knee_angle_deg")
    ap.add_argument("--subject", help=f"leg name ({', '.join(SUBJECTS)}) or .toml file; default: the file's "
                    "'# subject:' line, else S6L")
    ap.add_argument("--fcm", type=fcm_arg, help="quadriceps Fcm of the model: first (default, or the file's "
                    "'# fcm:' line), updated, or N")
    ap.add_argument("--out", required=True, type=Path, help="output directory (diagnosis.json, .md, .png)")
    return ap


def _recording(args: argparse.Namespace):
    """The leg and the recording, checked before any work (SPEC 5; at least 3 s and one pulse)."""
    rec = read_protocol(args.recording, recording=True)  # another stimulator's PW, up to 1000 us (SPEC §1)
    subject = args.subject or rec.metadata.get("subject") or "S6L"
    fcm = args.fcm if args.fcm is not None else metadata_fcm(args.recording, rec.metadata)
    leg = load_subject(subject, fcm=fcm)
    recorded_at = metadata_frequency(args.recording, rec.metadata, leg)  # the recording's own pulses
    if rec.knee_angle_deg is None:
        raise ProtocolError(f"{args.recording}: no 'knee_angle_deg' values: a recording needs the measured angle")
    from fes_gym.diagnose.core import refusal

    why = refusal(rec.t_s, rec.pw_q_us, rec.pw_h_us, rec.knee_angle_deg)
    if why:
        raise ProtocolError(f"{args.recording}: {why}")
    for key, given, used in (("subject", args.subject, leg.name), ("fcm", args.fcm, leg.fcm)):
        in_file = rec.metadata.get(key, used).strip()
        if given is not None and in_file != used:  # said (once all checks passed), never silent
            print(f"{args.recording}: --{key} {given} overrides the file's '# {key}: {in_file}'", file=sys.stderr)
    if recorded_at.frequency_hz != leg.frequency_hz:  # a progress line: an error after it stays the one line
        print(f"diagnose: {args.recording}: stimulated at {recorded_at.frequency_hz:g} Hz ('# frequency_hz:'), the leg "
              f"{leg.name} at {leg.frequency_hz:g} Hz: modelled at the recording's {recorded_at.frequency_hz:g} Hz",
              file=sys.stderr)
    return recorded_at, rec, subject


def _main(argv: list[str] | None = None) -> int:
    from fes_gym.diagnose.core import diagnose
    from fes_gym.diagnose.report import OUTPUT_NAMES, paragraph, write_outputs

    args = _parser().parse_args(argv)
    leg, rec, subject = _recording(args)
    with Outputs(inputs=[args.recording, subject if subject.endswith(".toml") else None]) as outputs:
        outputs.folder(args.out, "--out")
        paths = {name: outputs.file(args.out / name, "--out") for name in OUTPUT_NAMES}
        try:
            d = diagnose(leg, rec.t_s, rec.pw_q_us, rec.pw_h_us, rec.knee_angle_deg, recorded_pw=True,
                         progress=lambda line: print(f"diagnose: {line}", file=sys.stderr, flush=True))
        except ValueError as exc:  # e.g. a sampling interval the integrator cannot align with
            raise ProtocolError(f"{args.recording}: {exc}") from None
        if d.pw_recorded_max_us is not None:
            print(f"note: {args.recording}: PW up to {d.pw_recorded_max_us:g} us exceeds the {leg.pw_max_us:g} us "
                  "safety limit, taken as recorded (a recording, not a pattern to deliver)", file=sys.stderr)
        write_outputs(d, paths, args.recording)
    print(paragraph(d))
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command: one line and exit 2 on bad input, exit 1 on an internal error (``--debug``: traceback)."""
    return run(_main, argv, prog=PROG)


if __name__ == "__main__":
    sys.exit(main())
