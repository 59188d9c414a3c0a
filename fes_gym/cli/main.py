"""``kneefes <subcommand> [ARGS]``: every command of the toolkit, from one table. ``kneefes --help`` lists them
without importing any of them (nothing is compiled); ``kneefes SUBCOMMAND --help`` shows one command's options.
Each subcommand is also ``python -m MODULE`` (the alias column), kept for scripts."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from typing import NamedTuple


class Subcommand(NamedTuple):
    module: str  # defines ``main(argv) -> int``
    alias: str  # the ``python -m`` name that runs the same command
    summary: str


SUBCOMMANDS = {
    "simulate": Subcommand("fes_gym.cli.simulate", "fes_gym.simulate",
                           "simulate a SPEC 5 protocol on a leg: knee angle and muscle forces"),
    "synthesize": Subcommand("fes_gym.synthesize", "fes_gym.synthesize",
                             "the paper's optimal stimulation pattern (strategies 1-3, reduced system)"),
    "diagnose": Subcommand("fes_gym.diagnose.__main__", "fes_gym.diagnose",
                           "name the physics a recording shows beyond the model (SPEC 6)"),
    "identify": Subcommand("fes_gym.identify", "fes_gym.identify",
                           "identify a leg from recordings: a leg file and identify.json (SPEC 7)"),
    "realdata": Subcommand("fes_gym.realdata.session", "fes_gym.realdata",
                           "a lab's real session: identify, forecast and diagnose every trial (SPEC 8)"),
    "twin": Subcommand("fes_gym.realdata.twin", "fes_gym.realdata.twin",
                       "the lab's closed-loop controllers replayed on a real session's identified leg (SPEC 8)"),
    "ema": Subcommand("fes_gym.datasets.ema", "fes_gym.datasets.ema",
                      "convert one of the lab's .mat logs into a SPEC 5 recording"),
    "generate": Subcommand("fes_gym.diagnose.generator", "fes_gym.diagnose.generator",
                           "a recording generated with a known effect added (for diagnosis tests)"),
    "bench": Subcommand("fes_gym.bench", "fes_gym.bench", "speed of the simulator, env, synthesis and diagnosis, "
                        "as ratios in one run"),
}


def usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    rows = "\n".join(f"  {name:<{width}}  {cmd.summary}" for name, cmd in SUBCOMMANDS.items())
    return (f"usage: kneefes SUBCOMMAND [ARGS] (kneefes SUBCOMMAND --help for its options)\n\n"
            f"KneeFES: FES of the paralysed knee (Benoussaad et al. 2015). Subcommands:\n{rows}\n")


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:  # bad usage: one line, as for an unknown subcommand
        print(f"kneefes: error: no subcommand; one of: {', '.join(SUBCOMMANDS)} (kneefes --help)", file=sys.stderr)
        return 2
    if args[0] in ("-h", "--help"):
        print(usage(), end="")
        return 0
    if args[0] == "--version":
        from fes_gym import __version__

        print(f"kneefes {__version__}")
        return 0
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"kneefes: error: unknown subcommand {name!r}; one of: {', '.join(SUBCOMMANDS)}", file=sys.stderr)
        return 2
    from fes_gym.cli import common

    common._prog_override = f"kneefes {name}"
    try:
        command = importlib.import_module(SUBCOMMANDS[name].module)
        return common.run(command.main, rest, prog=f"kneefes {name}")
    finally:
        common._prog_override = None


if __name__ == "__main__":
    sys.exit(main())
