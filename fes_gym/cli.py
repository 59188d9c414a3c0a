"""What every command line of the project shares: one-line errors and exit code 2 for bad usage or input."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path


class UsageError(Exception):
    """Bad arguments or input: reported on one line, exit code 2."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: ...``) with exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def check_output_files(*targets: str | None) -> None:
    """Refuse, before any work, an output file whose folder is missing or that names a folder (None: not asked)."""
    for target in targets:
        if target and not Path(target).resolve().parent.is_dir():
            raise UsageError(f"output folder of {target!r} does not exist")
        if target and Path(target).is_dir():
            raise UsageError(f"{target!r} is a folder, not a file name")


def run(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None, prog: str = "") -> int:
    """Run ``main``; turn input errors (ValueError and its kin, OSError) into one line on stderr and exit 2."""
    try:
        return main(argv)
    except (UsageError, ValueError, OSError) as exc:
        msg = str(exc).replace("\n", " ")
        print(f"{prog}: error: {msg}" if prog else f"error: {msg}", file=sys.stderr)
        return 2
