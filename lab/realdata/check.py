"""What the laboratory's checks on a real session share: the command line around their ``run``."""

from __future__ import annotations

import sys
import time
from argparse import ArgumentParser
from typing import Callable

from fes_gym.cli.common import Outputs
from fes_gym.cli.common import run as run_command
from fes_gym.io import json_text


def check_main(parser: ArgumentParser, argv, json_name: str, run: Callable, readme: Callable) -> int:
    """Parse ``argv``, run ``run(args, progress)`` (progress lines go to stderr) and write its result as
    ``--out``/``json_name`` and ``--out``/README.md (``readme(result, command)``), all or nothing; bad input is
    one line and exit 2 (``fes_gym.cli.common.run``)."""
    return run_command(lambda given: _check(parser, given, json_name, run, readme), argv, prog=parser.prog)


def _check(parser: ArgumentParser, argv, json_name: str, run: Callable, readme: Callable) -> int:
    args = parser.parse_args(argv)
    tag = parser.prog.rsplit(".", 1)[-1]

    def progress(text: str) -> None:
        print(f"[{tag} {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)

    command = " ".join([parser.prog, *(sys.argv[1:] if argv is None else argv)])
    with Outputs() as outputs:
        outputs.folder(args.out, "--out")
        result = run(args, progress)
        outputs.file(args.out / json_name).write_text(json_text(result), encoding="utf-8")
        outputs.file(args.out / "README.md").write_text(readme(result, command), encoding="utf-8")
    return 0
