"""``kneefes simulate`` (alias ``python -m fes_gym.simulate``): simulate a SPEC 5 protocol or recording and write
it back with the knee angle and muscle forces (the library is ``fes_gym.simulator``)::

    python -m fes_gym.simulate PROTOCOL.csv --subject S6L [--fcm updated] [--muscle-model ding] [--fatigue] \
        --out SIM.csv [--plot SIM.png]

A recording (a measured angle, or PW marked as recorded) may hold PW up to 1000 us: it is taken as
recorded and said so on stderr and in the output's metadata; a protocol above the leg's PW_max is
refused (SPEC 1). A file's ``# frequency_hz:`` sets the stimulation frequency (10-100 Hz). Bad input:
one line on stderr, exit code 2, no output file. The output's ``# muscle_model:`` names the muscles' model
(``--muscle-model``, else the leg file's own).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from fes_gym.cli.common import (
    IMAGE_SUFFIXES,
    ArgumentParser,
    Outputs,
    UsageError,
    add_leg_options,
    leg_from_options,
    metadata_fcm,
    metadata_frequency,
)
from fes_gym.io import (
    Protocol,
    marked_recorded,
    metadata_flag,
    parse_protocol,
    read_lines,
    recording_currents,
    write_protocol,
)
from fes_gym.model import LegParams
from fes_gym.model.muscles import muscle_model_of
from fes_gym.plotting import plot_simulation
from fes_gym.simulator import check_physical, pw_above_limit_us, simulate


def _parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="python -m fes_gym.simulate",
        description="Simulate a SPEC 5 stimulation protocol and write it back with the knee angle and muscle forces.",
    )
    parser.add_argument("protocol", help="SPEC 5 CSV: time_s, pw_quadriceps_us[, pw_hamstrings_us]")
    add_leg_options(parser, subject_default=None, fcm_default=None,
                    default_note="default: the file's '# subject:' / '# fcm:' (first if absent)", muscle_model=True)
    parser.add_argument("--fatigue", action=argparse.BooleanOptionalAction, default=None,
                        help="time-varying Fcm (SPEC 2 fitness model, defaults); "
                             "default: the file's '# fatigue:' (off if absent)")
    parser.add_argument("--method", choices=("fast", "reference"), default="fast", help="integrator (default fast)")
    parser.add_argument("--out", required=True, help="output CSV")
    parser.add_argument("--plot", help="also save a PNG figure here")
    return parser


def _read_input(path: str, lines: list[str], leg: LegParams, header: Protocol) -> Protocol:
    """A recording (a measured angle, or PW marked as recorded) is taken as recorded, up to 1000 us;
    anything else is a protocol and must stay within the leg's PW_max (SPEC 1)."""
    if header.knee_angle_deg is not None or marked_recorded(header.metadata):
        return header
    if max(header.pw_q_us.max(), header.pw_h_us.max()) <= leg.pw_max_us:
        return replace(header, recorded_pw=False)
    return parse_protocol(path, lines, leg.pw_max_us)  # raises, naming the first sample above the limit


def _say_overrides(args: argparse.Namespace, meta: dict[str, str], leg: LegParams) -> None:
    """A command-line choice that replaces the file's own line is said on stderr, never silently."""
    if args.subject is not None and meta.get("subject") not in (None, leg.name):
        print(f"{args.protocol}: --subject {args.subject} overrides the file's '# subject: {meta['subject']}'",
              file=sys.stderr)
    if args.fcm is not None and meta.get("fcm", leg.fcm).strip() != leg.fcm:
        print(f"{args.protocol}: --fcm {args.fcm} overrides the file's '# fcm: {meta['fcm']}'", file=sys.stderr)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    with Outputs(inputs=[args.protocol, args.subject if str(args.subject).endswith(".toml") else None]) as out:
        plot_tmp = out.file(args.plot, "--plot", IMAGE_SUFFIXES) if args.plot else None
        return _main(args, out.file(args.out, "--out"), plot_tmp)


def _leg_and_input(args: argparse.Namespace) -> tuple[LegParams, Protocol, bool]:
    """The leg (the file's lines where no option overrides them), the checked input, and whether fatigue is on."""
    lines = read_lines(args.protocol)  # once: a pipe cannot be read twice
    header = parse_protocol(args.protocol, lines, recording=True)
    meta = header.metadata
    subject = args.subject or meta.get("subject")
    if not subject:
        raise UsageError("no subject: pass --subject or put '# subject: NAME' in the file")
    fcm = args.fcm if args.fcm is not None else metadata_fcm(args.protocol, meta)
    fatigue = args.fatigue if args.fatigue is not None else metadata_flag(args.protocol, meta, "fatigue")
    leg = metadata_frequency(args.protocol, meta, leg_from_options(args, subject, fcm))
    return leg, _read_input(args.protocol, lines, leg, header), fatigue


def _main(args: argparse.Namespace, out_tmp, plot_tmp) -> int:
    """Simulate into the temporary files that ``main``'s Outputs moves into place on success."""
    leg, proto, fatigue = _leg_and_input(args)
    meta = proto.metadata
    top_us = pw_above_limit_us(leg, proto.pw_q_us, proto.pw_h_us)
    recorded = top_us is not None
    if recorded:
        print(f"{args.protocol}: PW up to {top_us:g} us, above the "
              f"{leg.pw_max_us:g} us safety limit, taken as recorded (a recording, not a pattern to deliver)",
              file=sys.stderr)
    # a recording's stimulation current (its '# current_*' metadata), which a leg file's curves may refer to
    res = simulate(leg, proto.t_s, proto.pw_q_us, proto.pw_h_us, fatigue=fatigue, method=args.method,
                   recorded_pw=recorded, currents_ma=recording_currents(proto))
    check_physical(res, args.protocol)
    _say_overrides(args, meta, leg)  # once nothing can fail any more: an error stays one line
    out_meta = dict(meta)
    out_meta.update(subject=leg.name, frequency_hz=f"{leg.frequency_hz:g}", fcm=leg.fcm,
                    fatigue="on (SPEC defaults)" if fatigue else "off", muscle_model=muscle_model_of(leg).name)
    out_meta.setdefault("notes", f"simulated by fes_gym.simulate ({args.method} path)")
    write_protocol(out_tmp, proto.t_s, proto.pw_q_us, proto.pw_h_us, knee_angle_deg=res.theta_deg,
                   quadriceps_force_n=res.fq_n, hamstrings_force_n=res.fh_n, metadata=out_meta,
                   recorded_pw=recorded or marked_recorded(meta))
    if args.plot:
        plot_simulation(res, plot_tmp, measured_deg=proto.knee_angle_deg)
    print(f"{args.out}: {len(res.t_s)} samples, {res.t_s[-1] - res.t_s[0]:g} s, knee angle "
          f"{res.theta_deg.min():.1f} to {res.theta_deg.max():.1f} deg")
    return 0
