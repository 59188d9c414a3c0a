"""What every command line of the project shares: one parser class (one-line errors, exit code 2 for bad
usage or input, ``--debug``), the leg options (``--subject``, ``--fcm``, ``--muscle-model``), argument types that
refuse NaN and out-of-range numbers, and ``Outputs``: every file a command writes goes to a temporary name beside it
and is moved into place only when the whole command succeeded (never a partial output, never an input
overwritten)."""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path

from fes_gym.errors import InputError, SolveFailed
from fes_gym.io import metadata_frequency_hz, not_replaceable, umask_mode
from fes_gym.model import FCM_RANGE_N, LegParams
from fes_gym.model.limits import FCM_NOTE, check_range

FCM_NAMES = ("first", "updated")
_prog_override: str | None = None  # set by ``fes_gym.cli.main`` for the subcommand it runs


class UsageError(InputError):
    """Bad arguments or input: reported on one line, exit code 2."""


class CommandFailed(SolveFailed):
    """The command ran but its result is not acceptable (a failed solve): one line, exit code 1, nothing written."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line (``prog: error: ...``) with exit code 2; every command takes
    ``--debug`` (``run`` then shows the traceback of an error)."""

    def __init__(self, *args, **kwargs):
        if _prog_override:  # run as ``kneefes <subcommand>``: usage lines name that, not the module alias
            kwargs["prog"] = _prog_override
        super().__init__(*args, **kwargs)
        self.add_argument("--debug", action="store_true", help="on an error, show the Python traceback")

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")

    def _get_value(self, action, arg_string):
        """An empty value is no name, number or path (``--out ''`` was the current folder, ``--subject ''`` the
        file's own): refused, as argparse refuses a bad one."""
        if arg_string == "":
            raise argparse.ArgumentError(action, "an empty value: not a name, a number or a path")
        return super()._get_value(action, arg_string)


def load_yaml(text: str):
    """A user's YAML file (a train config, a sweep): ``yaml.safe_load``, but a key given twice in one mapping is a
    ``yaml.YAMLError`` naming it and its line (PyYAML keeps the last one, silently)."""
    import yaml

    class UniqueKeys(yaml.SafeLoader):
        pass

    def mapping(loader, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"key {key!r} given twice", key_node.start_mark)
            seen.add(key)
        return loader.construct_mapping(node, deep)

    UniqueKeys.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    return yaml.load(text, Loader=UniqueKeys)  # a SafeLoader: plain data only


def options_argv(options: dict, where: str, parser: argparse.ArgumentParser | None = None,
                 refused: tuple[str, ...] = ()) -> list[str]:
    """A command line from a mapping of long option names (a config file's, a sweep's ``train``): true for a flag,
    a list for an option of several values, null or false left out. Given the command's ``parser``, an unknown or
    ``refused`` name and a value that does not fit its option (``option_misfit``) are ``parser.error``s naming
    ``where``."""
    known = {} if parser is None else {f: a for a in parser._actions for f in a.option_strings}
    argv: list[str] = []
    for key, value in options.items():
        flag = f"--{key}"
        if parser is not None:
            if flag not in known or key in refused:
                parser.error(f"{where}: unknown option {key!r}")
            misfit = option_misfit(known[flag], value)
            if misfit:
                parser.error(f"{where}: option {key!r} = {value!r}: {misfit}")
        if value is True:
            argv.append(flag)
        elif isinstance(value, list):
            argv += [flag, *map(str, value)]
        elif value is not None and value is not False:
            argv += [flag, str(value)]
    return argv


def option_misfit(action: argparse.Action, value) -> str | None:
    """Why a mapping's value does not fit its option (None: it fits; null is the option's default): a flag takes
    true or false, an option of one value neither a list nor true/false (``timesteps: false`` was left out)."""
    if value is None:
        return None
    if action.nargs == 0:
        return None if isinstance(value, bool) else "true or false (a flag)"
    if isinstance(value, bool):
        return None if action.nargs == "?" else "needs a value, not true or false"
    if isinstance(value, list) and action.nargs in (None, "?"):
        return "one value, not a list"
    return None


class FcmError(UsageError, argparse.ArgumentTypeError):
    """A bad ``--fcm`` value: argparse reports it as an argument error, ``run`` as a usage error."""


def fcm_arg(text: str, what: str = "Fcm") -> str | float:
    """The value of ``--fcm`` (or of the line ``what`` of a file, ``metadata_fcm``): 'first', 'updated' or a
    force in N (also "270 N", as the commands write it back)."""
    if text in FCM_NAMES:
        return text
    try:
        value = float(str(text).removesuffix("N").strip())
    except ValueError:
        raise FcmError(f"{what} = {text!r}: must be 'first', 'updated' or a force in N") from None
    try:
        return check_range(what, value, FCM_RANGE_N, "N", FCM_NOTE)
    except InputError as exc:
        raise FcmError(str(exc)) from None


def metadata_fcm(src: str, metadata: dict[str, str]) -> str | float:
    """The Fcm of a file's ``# fcm:`` line ('first' without one); a bad one is named by its file and key."""
    return fcm_arg(metadata.get("fcm") or "first", f"{src}: metadata key 'fcm'")


def metadata_frequency(src: str, metadata: dict[str, str], leg: LegParams) -> LegParams:
    """``leg`` stimulated at the file's ``# frequency_hz:`` when it gives one (SPEC 1: 10-100 Hz)."""
    freq = metadata_frequency_hz(src, metadata)
    return leg if freq is None else replace(leg, frequency_hz=freq)


def add_leg_options(parser: argparse.ArgumentParser, *, subject_default: str | None = "S6L",
                    fcm_default: str | None = "first", default_note: str = "", muscle_model: bool = False) -> None:
    """``--subject`` (a leg name of ``fes_gym.subjects.SUBJECTS`` or a leg .toml file) and ``--fcm``
    (``fcm_arg``). ``default_note`` says where a None default is taken from. ``muscle_model``: also
    ``--muscle-model`` (default: the leg's own), for a command that builds its leg with ``leg_from_options``."""
    from fes_gym.model.muscles import MUSCLE_MODELS
    from fes_gym.subjects import SUBJECTS

    subject_default_text = f"default {subject_default}" if subject_default else default_note
    parser.add_argument("--subject", default=subject_default,
                        help=f"leg name ({' '.join(SUBJECTS)}) or leg .toml file; {subject_default_text}")
    fcm_default_text = f"default {fcm_default}" if fcm_default else default_note
    parser.add_argument("--fcm", default=fcm_default, type=fcm_arg,
                        help=f"quadriceps Fcm of the model: first, updated, or a force in N; {fcm_default_text}")
    if muscle_model:
        parser.add_argument("--muscle-model", choices=tuple(MUSCLE_MODELS),
                            help="the muscles' model: huxley (the paper's) or ding (Ding et al. 2003/2007; where the "
                                 "leg file has no [ding.*] values, plausible ones for the leg's Fcm); default: the "
                                 "leg file's own")


def leg_from_options(args: argparse.Namespace, subject: str, fcm: str | float) -> LegParams:
    """The leg of ``add_leg_options``: ``subject`` at ``fcm`` (the command's choice from its options and input),
    its muscles following ``--muscle-model`` where the command takes it and it is given."""
    from fes_gym.model.muscles import with_muscle_model
    from fes_gym.subjects import load_subject

    leg = load_subject(subject, fcm)
    name = getattr(args, "muscle_model", None)  # None also for a command without the option
    return leg if name is None else with_muscle_model(leg, name)


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through ``Outputs``: never a partial file."""
    with Outputs() as out:
        out.file(path, str(path)).write_text(text, encoding="utf-8")
    return Path(path)


def same_file(a: str | Path, b: str | Path) -> bool:
    """True when two paths name one file, after resolving links and relative paths (and hard links); a path
    through a symlink loop names no file (its reader or writer refuses it)."""
    pa, pb = Path(a), Path(b)
    try:
        if pa.exists() and pb.exists():
            return os.path.samefile(pa, pb)
        return pa.resolve() == pb.resolve()
    except (RuntimeError, OSError):  # Python < 3.13 raises RuntimeError("Symlink loop ...") from resolve
        return False


def _special(path: Path, what: str, *, folder: bool = False) -> None:
    """Refuse an output through a symlink loop, or one that is a device, FIFO or socket (``not_replaceable``;
    a folder given as a file name is named by ``file`` itself)."""
    why = not_replaceable(path, folder=folder)
    if why:
        raise UsageError(f"{what} {path}: {why}")


def input_folder(path: str | Path, what: str) -> Path:
    """A folder a command reads: it must exist and be a folder (a typo is an error, never an empty result)."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise UsageError(f"{what} {path}: no such folder") from None
    except OSError as exc:
        why = "leads through a symlink loop" if exc.errno == errno.ELOOP else f"cannot read ({exc.strerror})"
        raise UsageError(f"{what} {path}: {why}") from None
    if not stat.S_ISDIR(mode):
        raise UsageError(f"{what} {path}: not a folder")
    return path


IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


class Outputs:
    """The files (and folders) one command writes, all or none.

    ``file(path, what)`` checks an output before any work (its folder exists and can be written, it is not
    a folder, a device, FIFO or socket, nor read-only, not one of ``inputs``) and reserves a temporary file
    beside it (a symlink is written through: beside its target), with the same suffix so that writers that look
    at it (matplotlib) keep the format; the command writes the temporary path. ``commit()`` moves every temporary
    file into place, with the user's umask mode; a failure before it removes them (and any folder ``folder``
    created), so no partial output and no half-overwritten result. Use as a context manager: committed on
    success, discarded on an exception.
    """

    def __init__(self, inputs: Iterable[str | Path | None] = ()):
        self.inputs = [Path(p) for p in inputs if p]
        self.pending: dict[Path, tuple[Path, str]] = {}  # temporary path -> (final path, argument)
        self.made_dirs: list[Path] = []

    def _refuse_input(self, path: Path, what: str) -> None:
        for source in self.inputs:
            if same_file(path, source):
                raise UsageError(f"{what} {path}: is the input file {source}; refusing to overwrite it")

    def _refuse_twice(self, path: Path, what: str) -> None:
        for final, other in self.pending.values():
            if final.resolve() == path.resolve():
                raise UsageError(f"{what} {path}: is already the output of {other}")

    def folder(self, path: str | Path, what: str = "--out", *, create: bool = True, parents: bool = False) -> Path:
        """A folder outputs go into: must be a writable folder, or (``create``) be made inside an existing one
        (``parents``: with its missing ancestors too); what it made is removed again on a failure."""
        path = Path(path)
        _special(path, what, folder=True)
        self._refuse_twice(path, what)
        if path.exists() and not path.is_dir():
            raise UsageError(f"{what} {path}: exists and is not a folder")
        if not path.exists():
            parent = path.resolve().parent
            if create and parents and not parent.exists():
                self.folder(parent, what, parents=True)
            if not create or not parent.is_dir():
                raise UsageError(f"{what} {path}: folder does not exist")
            _check_writable_dir(parent, what, path)
            try:
                path.mkdir()
                self.made_dirs.append(path)
            except FileExistsError:  # made meanwhile by another process (parallel sweep trials): theirs, kept
                if not path.is_dir():
                    raise UsageError(f"{what} {path}: exists and is not a folder") from None
        _check_writable_dir(path, what, path)
        self._refuse_input(path, what)
        return path

    def adopt(self, scratch: Path, target: Path, what: str = "--out") -> None:
        """Every file written into ``scratch`` (a folder on ``target``'s file system, e.g. inside it) becomes an
        output at the same relative path under ``target``: for writers that fill a folder themselves."""
        for drawn in sorted(p for p in Path(scratch).rglob("*") if p.is_file()):
            dest = Path(target) / drawn.relative_to(scratch)
            self.folder(dest.parent, what, parents=True)
            os.replace(drawn, self.file(dest, what))

    def file(self, path: str | Path, what: str = "--out", suffixes: Sequence[str] = ()) -> Path:
        """Check the output ``path`` (its suffix one of ``suffixes`` when given) and return the temporary
        path to write instead."""
        if str(path).endswith(("/", os.sep)):  # Path() drops the '/' of a folder's name
            raise UsageError(f"{what} {path}: ends in '/', a folder, not a file name")
        path = Path(path)
        _special(path, what)
        # a link's target is what is written, in its own suffix's format (a.png -> t.txt failed after the work)
        named = path.resolve() if path.is_symlink() else path
        if suffixes and named.suffix.lower() not in suffixes:
            link = f" (a link to {named})" if named != path else ""
            raise UsageError(f"{what} {path}{link}: unknown format {named.suffix or '(none)'!r}; use "
                             f"{', '.join(suffixes)}")
        if path.is_dir():
            raise UsageError(f"{what} {path}: is a folder, not a file name")
        parent = path.resolve().parent
        if not parent.is_dir():
            raise UsageError(f"{what} {path}: folder {parent} does not exist")
        _check_writable_dir(parent, what, path)
        if path.exists() and not os.stat(path).st_mode & 0o222:
            raise UsageError(f"{what} {path}: exists and is read-only; refusing to replace it")
        self._refuse_input(path, what)
        self._refuse_twice(path, what)
        # a link is written through, as '>' writes: renamed over the link, the temporary file beside its target
        path = named  # failed across file systems after the work (--out /dev/stdout)
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f"{path.suffix}.part{path.suffix}",
                                       dir=parent)
        except OSError as exc:
            raise UsageError(f"{what} {path}: cannot write there ({exc.strerror})") from None
        os.close(fd)
        self.pending[Path(tmp)] = (path, what)
        return Path(tmp)

    def commit(self) -> None:
        for final, what in self.pending.values():  # again: one may have been put there while the command ran
            _special(final, what)
        mode = umask_mode()
        for tmp, (final, _) in list(self.pending.items()):
            os.chmod(tmp, mode)
            os.replace(tmp, final)
            del self.pending[tmp]

    def discard(self) -> None:
        for tmp in self.pending:
            tmp.unlink(missing_ok=True)
        self.pending.clear()
        for folder in reversed(self.made_dirs):
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        self.made_dirs.clear()

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            names = dict(self.pending)
            self.discard()
            if isinstance(exc, OSError) and exc.filename:
                _rename_error(exc, names)
            return
        names = dict(self.pending)
        try:
            self.commit()
        except UsageError:
            self.discard()
            raise
        except OSError as err:
            self.discard()
            _rename_error(err, names)
            raise


def _rename_error(exc: OSError, names: dict[Path, tuple[Path, str]]) -> None:
    """An OSError on a temporary file is reported with the output's own name and argument."""
    for tmp, (final, what) in names.items():
        if str(tmp) in (str(exc.filename), str(exc.filename2)):
            raise UsageError(f"{what} {final}: cannot write ({exc.strerror})") from None


def _check_writable_dir(folder: Path, what: str, path: Path) -> None:
    """A folder marked read-only is refused even for a user (root) whom the system would let write."""
    if not os.access(folder, os.W_OK | os.X_OK) or not os.stat(folder).st_mode & 0o222:
        raise UsageError(f"{what} {path}: folder {folder} is not writable")


def finite_float(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi] (or (lo, hi] with ``lo_open``); NaN and inf refused."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        low_ok = value > lo if lo_open else value >= lo
        if not math.isfinite(value) or not low_ok or value > hi:
            bounds = [f"{'>' if lo_open else '>='} {lo:g}"] if lo > -math.inf else []
            bounds += [f"<= {hi:g}"] if hi < math.inf else []
            raise argparse.ArgumentTypeError(f"must be a finite number {' and '.join(bounds)}, got {text!r}".replace(
                "number , got", "number, got"))
        return value
    return parse


def int_in(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An argparse type: a whole number >= lo (and <= hi)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must be a whole number >= {lo}" + (f" and <= {hi}" if hi else "")
                                             + f", got {text!r}")
        return value
    return parse


def run(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None, prog: str = "") -> int:
    """Run ``main``: input errors (UsageError, ValueError and its kin, OSError) are one line on stderr and
    exit 2; any other error is one line and exit 1, with the traceback only under ``--debug``."""
    args = list(sys.argv[1:] if argv is None else argv)
    prog = _prog_override or prog  # a module's own run inside ``kneefes`` names the subcommand, not the alias
    label = f"{prog}: error" if prog else "error"
    try:
        with _terminate_as_exception():
            return main(argv)
    except (UsageError, ValueError, OSError) as exc:
        if "--debug" in args:
            raise
        print(f"{label}: {_one_line(exc)}", file=sys.stderr)
        return 2
    except SolveFailed as exc:
        if "--debug" in args:
            raise
        print(f"{label}: {_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{label}: interrupted; nothing written", file=sys.stderr)
        return 130
    except Terminated:
        print(f"{label}: terminated (SIGTERM); nothing written", file=sys.stderr)
        return 128 + signal.SIGTERM
    except Exception as exc:  # noqa: BLE001 - the promise is one line, never a traceback
        if "--debug" in args:
            raise
        print(f"{label}: internal error: {type(exc).__name__}: {_one_line(exc)} (run again with --debug for the "
              "traceback)", file=sys.stderr)
        return 1


class Terminated(BaseException):
    """SIGTERM arrived (``kill``, a sweep's Ray worker gone): raised where the command is, so that its outputs are
    discarded as on Ctrl-C rather than left as temporary files. A BaseException: no ``except Exception`` stops it."""


@contextlib.contextmanager
def _terminate_as_exception():
    """SIGTERM raises Terminated while the block runs (in the main thread: elsewhere Python cannot take signals)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        signal.signal(signal.SIGTERM, previous)  # a second SIGTERM is not held up by the clean-up
        raise Terminated

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split()) or type(exc).__name__
    return msg if len(msg) <= 500 else msg[:497] + "..."
