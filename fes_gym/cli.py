"""What every command line of the project shares: one parser class (one-line errors, exit code 2 for bad
usage or input), the leg options (``--subject``, ``--fcm``), output checks and atomic writes."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

FCM_NAMES = ("first", "updated")


class UsageError(Exception):
    """Bad arguments or input: reported on one line, exit code 2."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: ...``) with exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


class FcmError(UsageError, argparse.ArgumentTypeError):
    """A bad ``--fcm`` value: argparse reports it as an argument error, ``run`` as a usage error."""


def fcm_arg(text: str) -> str | float:
    """The value of ``--fcm`` (or of a file's ``# fcm:``): 'first', 'updated' or a force in N (also
    "270 N", as the commands write it back)."""
    if text in FCM_NAMES:
        return text
    try:
        value = float(str(text).removesuffix("N").strip())
    except ValueError:
        raise FcmError(f"--fcm must be 'first', 'updated' or a force in N, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise FcmError(f"--fcm must be a positive, finite force in N, got {text!r}")
    return value


def add_leg_options(parser: argparse.ArgumentParser, *, subject_default: str | None = "S6L",
                    fcm_default: str | None = "first", default_note: str = "") -> None:
    """``--subject`` (a leg name of ``fes_gym.subjects.SUBJECTS`` or a leg .toml file) and ``--fcm``
    (``fcm_arg``). ``default_note`` says where a None default is taken from."""
    from fes_gym.subjects import SUBJECTS

    subject_default_text = f"default {subject_default}" if subject_default else default_note
    parser.add_argument("--subject", default=subject_default,
                        help=f"leg name ({' '.join(SUBJECTS)}) or leg .toml file; {subject_default_text}")
    fcm_default_text = f"default {fcm_default}" if fcm_default else default_note
    parser.add_argument("--fcm", default=fcm_default, type=fcm_arg,
                        help=f"quadriceps Fcm of the model: first, updated, or a force in N; {fcm_default_text}")


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to a temporary file beside ``path``, then move it into place: never a partial file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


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
