"""python -m fes_gym.diagnose RECORDING.csv --subject S6L [--fcm first] --out DIR"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fes_gym.io import ProtocolError, read_protocol
from fes_gym.subjects import SubjectError, load_subject


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (SPEC: bad input never prints a traceback)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _fcm(value: str):
    if value in ("first", "updated"):
        return value
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--fcm must be 'first', 'updated' or a force in N, got {value!r}") from None


def main(argv: list[str] | None = None) -> int:
    ap = _Parser(prog="python -m fes_gym.diagnose",
                 description="Locate and name the physics a recording shows beyond the nominal model (SPEC 6).")
    ap.add_argument("recording", help="SPEC 5 CSV with knee_angle_deg")
    ap.add_argument("--subject", help="leg name (S6L, S7L, S9R, S9L, S10R) or .toml file; default: the file's "
                    "'# subject:' line, else S6L")
    ap.add_argument("--fcm", type=_fcm, help="quadriceps Fcm of the model: first (default, or the file's "
                    "'# fcm:' line), updated, or N")
    ap.add_argument("--out", required=True, type=Path, help="output directory (diagnosis.json, .md, .png)")
    args = ap.parse_args(argv)
    try:
        rec = read_protocol(args.recording, recording=True)  # another stimulator's PW, up to 1000 us (SPEC §1)
        subject = args.subject or rec.metadata.get("subject") or "S6L"
        fcm = args.fcm
        if fcm is None:
            try:
                fcm = _fcm(rec.metadata.get("fcm") or "first")
            except argparse.ArgumentTypeError:
                raise ProtocolError(f"{args.recording}: metadata key 'fcm' = {rec.metadata['fcm']!r}: must be "
                                    "first, updated or a force in N") from None
        leg = load_subject(subject, fcm=fcm)
        if rec.knee_angle_deg is None:
            raise ProtocolError(f"{args.recording}: no 'knee_angle_deg' values: a recording needs the measured angle")
        if rec.t_s[-1] - rec.t_s[0] < 3.0:
            raise ProtocolError(f"{args.recording}: recording lasts {rec.t_s[-1] - rec.t_s[0]:g} s; need at least 3 s")
        if not (rec.pw_q_us > 0).any() and not (rec.pw_h_us > 0).any():
            raise ProtocolError(f"{args.recording}: no pulse delivered (every PW is 0): nothing to diagnose")
        if args.out.exists() and not args.out.is_dir():
            raise ProtocolError(f"--out {args.out}: exists and is not a directory")
    except (ProtocolError, SubjectError, argparse.ArgumentTypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        from fes_gym.diagnose.core import diagnose
        from fes_gym.diagnose.report import paragraph, write_outputs

        d = diagnose(leg, rec.t_s, rec.pw_q_us, rec.pw_h_us, rec.knee_angle_deg, recorded_pw=True)
        if d.pw_recorded_max_us is not None:
            print(f"note: {args.recording}: PW up to {d.pw_recorded_max_us:g} us exceeds the {leg.pw_max_us:g} us "
                  "safety limit, taken as recorded (a recording, not a pattern to deliver)", file=sys.stderr)
        write_outputs(d, args.out, args.recording)
    except ValueError as exc:  # e.g. a sampling interval the integrator cannot align with
        print(f"error: {args.recording}: {exc}", file=sys.stderr)
        return 2
    print(paragraph(d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
