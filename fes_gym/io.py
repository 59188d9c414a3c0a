"""SPEC 5 files: stimulation protocols and recordings as CSV, read with checks, written atomically.

A file that cannot be used raises ``ProtocolError`` whose message is one line of the form
``FILE:LINE:COLUMN: problem`` (LINE and COLUMN 1-based; COLUMN names the header too).
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fes_gym.errors import InputError
from fes_gym.model import PW_RECORDED_LIMIT_US, PW_SAFETY_LIMIT_US
from fes_gym.model.limits import CURRENT_NOTE, CURRENT_RANGE_MA, KNEE_ANGLE_RANGE_DEG, TIME_RANGE_S, check_range

TIME = "time_s"
PW_Q = "pw_quadriceps_us"
PW_H = "pw_hamstrings_us"
ANGLE = "knee_angle_deg"
FORCE_Q = "quadriceps_force_n"
FORCE_H = "hamstrings_force_n"
COLUMNS = (TIME, PW_Q, PW_H, ANGLE, FORCE_Q, FORCE_H)
REQUIRED = (TIME, PW_Q)
OPTIONAL_VALUES = (ANGLE, FORCE_Q, FORCE_H)  # may be left empty (a protocol only to be simulated)
RANGES = {TIME: (TIME_RANGE_S, "s"), ANGLE: (KNEE_ANGLE_RANGE_DEG, "deg")}  # column -> (bounds, unit)
METADATA_ORDER = ("subject", "frequency_hz", "fcm", "fatigue", "pw", "notes")
# metadata "pw" of a file whose PW are a recording's, not a pattern to deliver (SPEC 1)
RECORDED_PW_NOTE = (f"recorded (as another stimulator delivered it, up to {PW_RECORDED_LIMIT_US:g} us; "
                    "not to be delivered)")


class ProtocolError(ValueError):
    """A protocol or recording file that breaks SPEC 5; the message names file, line and column."""


@dataclass
class Protocol:
    """The content of a SPEC 5 file. Arrays have one entry per sample."""

    t_s: np.ndarray
    pw_q_us: np.ndarray
    pw_h_us: np.ndarray
    knee_angle_deg: np.ndarray | None = None
    forces_n: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)
    path: str = ""
    recorded_pw: bool = False  # read as a recording: PW as another stimulator delivered it, up to 1000 us

    @property
    def pw_above_safety_limit(self) -> bool:
        """True when some PW exceeds the 420 us safety limit (possible only in a recording)."""
        return bool(max(self.pw_q_us.max(), self.pw_h_us.max()) > PW_SAFETY_LIMIT_US)

    @property
    def dt_s(self) -> float:
        return float((self.t_s[-1] - self.t_s[0]) / (len(self.t_s) - 1))


FLAG_WORDS = {"on": True, "yes": True, "true": True, "1": True, "off": False, "no": False, "false": False, "0": False}


def metadata_flag(src: str, metadata: dict[str, str], key: str, default: bool = False) -> bool:
    """A yes/no metadata line (``# fatigue: on``; also yes/true/1, off/no/false/0, with any words after,
    as in ``on (SPEC defaults)``); anything else is refused, never read as off."""
    if key not in metadata:
        return default
    words = metadata[key].strip().lower().split()
    if not words or words[0] not in FLAG_WORDS:
        raise ProtocolError(f"{src}: metadata key '{key}' = {metadata[key]!r}: must be on or off (yes/no)")
    return FLAG_WORDS[words[0]]


GAPS_KEY = "angle_gaps_s"  # recording metadata: spans without a measured angle


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[i0, i1) of every run of True in ``mask`` (a recording's rests, stretches left out, ...)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def measured_samples(rec: Protocol) -> np.ndarray:
    """True at each sample whose angle was measured: outside every span of the recording's ``angle_gaps_s``
    metadata (JSON ``[[start_s, end_s], ...]``, bridged by a reader, not measured), which the fit ignores."""
    text = rec.metadata.get(GAPS_KEY, "").strip()
    ok = np.ones(rec.t_s.size, bool)
    if not text:
        return ok
    try:
        spans = [(float(a), float(b)) for a, b in json.loads(text)]
    except (ValueError, TypeError):
        raise InputError(f"{rec.path}: metadata key '{GAPS_KEY}' = {text!r}: not a list of [start_s, end_s]"
                            ) from None
    for start, end in spans:
        ok &= ~((rec.t_s > start) & (rec.t_s < end))
    return ok


CURRENT_KEYS = {"quadriceps": "current_quadriceps_ma", "hamstrings": "current_hamstrings_ma"}  # recording metadata


def recording_currents(rec: Protocol) -> dict[str, float | None]:
    """Per muscle, the stimulation current (mA) from the recording's metadata (None: not recorded, or
    several levels such as ``"28, 30 (changed during the trial)"``, which no one current stands for)."""
    out: dict[str, float | None] = {}
    for m, key in CURRENT_KEYS.items():
        text = rec.metadata.get(key, "").strip()
        if text == "" or "," in text:
            out[m] = None
            continue
        try:
            value = float(text.removesuffix("mA").strip())
        except ValueError:
            raise InputError(f"{rec.path}: metadata key '{key}' = {text!r}: not a current in mA") from None
        out[m] = check_range(f"{rec.path}: metadata key '{key}'", value, CURRENT_RANGE_MA, "mA", CURRENT_NOTE)
    return out


def metadata_frequency_hz(src, metadata: dict[str, str]) -> float | None:
    """A file's ``# frequency_hz:`` (None without one), checked against SPEC 1's 10-100 Hz; a bad one is named by
    its file and key (``InputError``)."""
    from fes_gym.model import FREQUENCY_RANGE_HZ

    if "frequency_hz" not in metadata:
        return None
    what = f"{src}: metadata key 'frequency_hz'"
    try:
        value = float(metadata["frequency_hz"])
    except ValueError:
        raise InputError(f"{what} = {metadata['frequency_hz']!r}: not a number") from None
    return check_range(what, value, FREQUENCY_RANGE_HZ, "Hz")


def finite_json(value):
    """``value`` with every NaN or infinite number replaced by None (JSON's null: not computed), numpy scalars and
    arrays made plain, so that no file the project writes holds a NaN or an overflow (JSON has neither)."""
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [finite_json(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def json_text(value, indent: int | None = 1) -> str:
    """The JSON text of ``value`` as every command writes it: finite numbers only (``finite_json``), a newline."""
    return json.dumps(finite_json(value), indent=indent, allow_nan=False) + "\n"


def umask_mode(folder: bool = False) -> int:
    """The mode (0666, or 0777 for a folder, less the user's umask) that a plain ``open`` (``mkdir``) would give;
    mkstemp gives 0600 and mkdtemp 0700."""
    mask = os.umask(0)
    os.umask(mask)
    return (0o777 if folder else 0o666) & ~mask


def marked_recorded(metadata: dict[str, str]) -> bool:
    """True when a file's metadata marks its PW as a recording's (``write_protocol(recorded_pw=True)``)."""
    return metadata.get("pw", "").startswith("recorded")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


FILE_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
              (stat.S_ISSOCK, "a socket"))


def not_replaceable(path: str | Path, *, folder: bool = False) -> str | None:
    """Why ``path`` cannot be an output: it leads through a symlink loop, or it exists and is a device, FIFO or
    socket, which the temporary file renamed over it would replace (as root, ``/dev/null`` deleted); None when it
    is missing, a regular file or a folder. Only a stat: opening a FIFO would block."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:  # missing, or not reachable: the writer's own checks name it
        return "leads through a symlink loop" if exc.errno == errno.ELOOP else None
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    kind = next((name for test, name in FILE_KINDS if test(mode)), "a special file")
    return f"is {kind}, not a folder" if folder else f"is {kind}, not a regular file; refusing to replace it"


def unreadable(src: str | Path, exc: OSError) -> str:
    """One line for an input file that cannot be opened, naming it and why."""
    if isinstance(exc, FileNotFoundError):
        return f"{src}: no such file"
    if exc.errno == errno.ELOOP:
        return f"{src}: leads through a symlink loop"
    return f"{src}: cannot read ({exc.strerror or exc})"


def read_lines(path: str | Path) -> list[str]:
    """The lines of a SPEC 5 file, read once (a pipe such as /dev/stdin cannot be read again); a device other
    than a terminal is refused before reading (/dev/zero would fill the memory)."""
    src = str(path)
    try:
        with open(src, "rb") as fh:
            mode = os.fstat(fh.fileno()).st_mode
            if (stat.S_ISCHR(mode) or stat.S_ISBLK(mode)) and not fh.isatty():
                raise ProtocolError(f"{src}: is a device, not a file")
            return fh.read().decode("utf-8-sig").splitlines()
    except IsADirectoryError:
        raise ProtocolError(f"{src}: is a directory, not a CSV file") from None
    except OSError as exc:
        raise ProtocolError(unreadable(src, exc)) from None
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"{src}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _metadata(src: str, lines: list[str]) -> tuple[dict[str, str], int]:
    """The leading '# key: value' lines and the index of the header row."""
    metadata: dict[str, str] = {}
    i = 0
    while i < len(lines) and (lines[i].startswith("#") or not lines[i].strip()):
        body = lines[i][1:].strip() if lines[i].startswith("#") else ""
        if body:
            key, sep, value = body.partition(":")
            if not sep or not key.strip():
                raise ProtocolError(f"{src}:{i + 1}:1: metadata line must read '# key: value', got {lines[i]!r}")
            key, value = key.strip(), value.strip()
            if metadata.get(key, value) != value:  # the last one was taken, silently (e.g. two frequencies)
                raise ProtocolError(f"{src}:{i + 1}:1: metadata key {key!r} given twice, as {metadata[key]!r} and "
                                    f"{value!r}")
            metadata[key] = value
        i += 1
    if i == len(lines):
        raise ProtocolError(f"{src}:{i + 1}:1: no header row (expected e.g. '{TIME},{PW_Q},{PW_H}')")
    return metadata, i


def _header(src: str, line: str, line_no: int) -> list[str]:
    header = [h.strip() for h in line.split(",")]
    if TIME not in header and _is_number(header[0]):
        raise ProtocolError(f"{src}:{line_no}:1: no header row: the first line is data, expected column names "
                            f"such as '{TIME}'")
    for c, name in enumerate(header, start=1):
        if name not in COLUMNS:
            raise ProtocolError(f"{src}:{line_no}:{c}: unknown column {name!r} (allowed: {', '.join(COLUMNS)})")
        if header.index(name) != c - 1:
            raise ProtocolError(f"{src}:{line_no}:{c}: duplicate column {name!r}")
    for name in REQUIRED:
        if name not in header:
            raise ProtocolError(f"{src}:{line_no}:1: missing required column {name!r}")
    return header


def _rows(src: str, lines: list[str], header: list[str], first: int) -> tuple[range, range]:
    """The data rows' indices in ``lines`` and their line numbers, each row checked for its field count (a
    range, not the split rows: an hour at 100 Hz is 360,000 rows, whose cells ``_values`` splits one at a time)."""
    end = first
    for k in range(first, len(lines)):
        if not lines[k].strip():
            if any(s.strip() for s in lines[k + 1:]):
                raise ProtocolError(f"{src}:{k + 1}:1: blank line inside the data")
            break
        n_cells = lines[k].count(",") + 1
        if n_cells != len(header):
            raise ProtocolError(f"{src}:{k + 1}:1: {n_cells} fields, the header has {len(header)}")
        end = k + 1
    if end - first < 2:
        raise ProtocolError(f"{src}:{first + 1}:1: need at least two data rows, found {end - first}")
    return range(first, end), range(first + 1, end + 1)


def _values(src: str, header: list[str], lines: list[str], rows: range, line_numbers: range,
            pw_limit_us: float) -> dict[str, np.ndarray]:
    data = {name: np.empty(len(rows)) for name in header}
    for r, k in enumerate(rows):
        for c, (name, cell) in enumerate(zip(header, (s.strip() for s in lines[k].split(","))), start=1):
            where = f"{src}:{line_numbers[r]}:{c} ({name})"
            if cell == "" and name in OPTIONAL_VALUES:
                data[name][r] = math.nan
                continue
            try:
                v = float(cell)
            except ValueError:
                raise ProtocolError(f"{where}: not a number: {cell!r}") from None
            if not math.isfinite(v):
                raise ProtocolError(f"{where}: {cell!r} is not a finite number")
            if name in (PW_Q, PW_H):
                if v < 0:
                    raise ProtocolError(f"{where}: negative pulse width {v:g} us")
                if v > pw_limit_us:
                    raise ProtocolError(f"{where}: pulse width {cell} us exceeds PW_max = {pw_limit_us:g} us")
            data[name][r] = v
    return data


def _check_ranges(src: str, data: dict[str, np.ndarray], header: list[str], line_numbers: range) -> None:
    """Times and angles within their physical ranges (``RANGES``); an empty angle cell (NaN) is ``_angle``'s."""
    for name, (bounds, unit) in RANGES.items():
        if name not in data:
            continue
        bad = np.flatnonzero((data[name] < bounds[0]) | (data[name] > bounds[1]))  # NaN compares False
        if bad.size:
            r = int(bad[0])
            try:
                check_range(f"{src}:{line_numbers[r]}:{header.index(name) + 1} ({name})", float(data[name][r]),
                            bounds, unit)
            except InputError as exc:
                raise ProtocolError(str(exc)) from None


def _check_time(src: str, t: np.ndarray, tcol: int, line_numbers: range) -> None:
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        r = bad[0] + 1
        raise ProtocolError(f"{src}:{line_numbers[r]}:{tcol} ({TIME}): time {t[r]:.12g} s is not after the previous "
                            f"{t[r - 1]:.12g} s (time must increase strictly)")
    dt = steps[0]
    if dt < 1e-9:  # the grid counts whole nanoseconds: its refusal named no file
        raise ProtocolError(f"{src}:{line_numbers[1]}:{tcol} ({TIME}): step {dt:g} s is below the 1 ns the simulator "
                            "resolves")
    off = np.flatnonzero(np.abs(steps - dt) > 1e-6 + 1e-4 * dt)
    if off.size:
        r = off[0] + 1
        raise ProtocolError(f"{src}:{line_numbers[r]}:{tcol} ({TIME}): step {steps[r - 1]:g} s differs from the "
                            f"first step {dt:g} s (sampling must be uniform)")


def _angle(src: str, data: dict[str, np.ndarray], header: list[str], line_numbers: range) -> np.ndarray | None:
    if ANGLE not in data:
        return None
    a = data[ANGLE]
    missing = np.isnan(a)
    if missing.any() and not missing.all():
        r = int(np.flatnonzero(missing)[0])
        raise ProtocolError(f"{src}:{line_numbers[r]}:{header.index(ANGLE) + 1} ({ANGLE}): empty, but other samples "
                            "have an angle (leave the whole column empty for a protocol)")
    return None if missing.all() else a


def read_protocol(path: str | Path, pw_max_us: float = PW_SAFETY_LIMIT_US, *, recording: bool = False) -> Protocol:
    """Read and check a SPEC 5 CSV; PW must lie in [0, pw_max_us] (never above 420 us).

    ``recording=True`` reads what another stimulator delivered: PW up to 1000 us is accepted and taken
    as recorded (SPEC 1; ``Protocol.recorded_pw``), whatever ``pw_max_us`` says."""
    return parse_protocol(str(path), read_lines(path), pw_max_us, recording=recording)


def parse_protocol(src: str, lines: list[str], pw_max_us: float = PW_SAFETY_LIMIT_US, *,
                   recording: bool = False) -> Protocol:
    """``read_protocol`` of the lines ``read_lines`` read from the file ``src``."""
    pw_max_us = check_range("pw_max_us", pw_max_us, (0.0, PW_RECORDED_LIMIT_US), "us")  # NaN would be no limit
    limit_us = PW_RECORDED_LIMIT_US if recording else min(pw_max_us, PW_SAFETY_LIMIT_US)
    metadata, i = _metadata(src, lines)
    header = _header(src, lines[i], i + 1)
    rows, line_numbers = _rows(src, lines, header, i + 1)
    data = _values(src, header, lines, rows, line_numbers, limit_us)
    _check_ranges(src, data, header, line_numbers)
    t = data[TIME]
    _check_time(src, t, header.index(TIME) + 1, line_numbers)
    forces = {n: data[n] for n in (FORCE_Q, FORCE_H) if n in data and not np.isnan(data[n]).any()}
    return Protocol(
        t_s=t,
        pw_q_us=data[PW_Q],
        pw_h_us=data[PW_H] if PW_H in data else np.zeros_like(t),
        knee_angle_deg=_angle(src, data, header, line_numbers),
        forces_n=forces,
        metadata=metadata,
        path=src,
        recorded_pw=recording,
    )


def _value_format(name: str, values: np.ndarray, t: np.ndarray) -> str:
    """How a column of values is written: to 5 decimals; an angle that is NaN throughout as empty cells (a
    protocol, SPEC 5). Any other NaN or inf is refused: it would be written as 'nan', which no reader takes."""
    if name == ANGLE and np.isnan(values).all():
        return ""  # "".format(value) is the empty cell
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise ValueError(f"{name}: {values[bad[0]]} at t = {t[bad[0]]:.12g} s is not a finite number"
                         + (" (leave every angle empty for a protocol)" if name == ANGLE else ""))
    if name in RANGES:
        _check_written_range(name, values, t)
    return "{:.5f}"


def _sample_times(t_s) -> np.ndarray:
    """The times a file is written at, as its reader takes them: at least two, finite, increasing, in range."""
    t = np.asarray(t_s, float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"{TIME}: sample times must be finite, increase strictly and be at least two (SPEC 5)")
    _check_written_range(TIME, t, t)
    return t


def _check_written_range(name: str, values: np.ndarray, t: np.ndarray) -> None:
    """A column within the range its reader checks (``RANGES``): every file written reads back."""
    bounds, unit = RANGES[name]
    bad = np.flatnonzero((values < bounds[0]) | (values > bounds[1]))
    if bad.size:
        where = f"{name}[{bad[0]}]" if name == TIME else f"{name} at t = {t[bad[0]]:.12g} s"
        check_range(where, float(values[bad[0]]), bounds, unit)


WRITE_BLOCK_ROWS = 100_000  # rows formatted at a time: a 10-hour recording's lines all at once took ~0.4 GB


def _metadata_lines(meta: dict) -> list[str]:
    """The '# key: value' lines of ``meta`` (METADATA_ORDER first), each value on one line; a key the reader would
    split, strip or end (':', a line break, surrounding spaces) is refused: it would not read back."""
    for key in meta:
        # splitlines: the reader's own line breaks, \u2028 and \x85 too
        if not isinstance(key, str) or not key.strip() or key != key.strip() or ":" in key or key.splitlines() != [key]:
            raise ValueError(f"metadata key {key!r}: must be a non-empty name without ':', a line break or "
                             "surrounding spaces (a '# key: value' line)")
    ordered = [k for k in METADATA_ORDER if k in meta] + [k for k in meta if k not in METADATA_ORDER]
    return [f"# {k}: {' '.join(str(meta[k]).splitlines())}" for k in ordered]


def write_protocol(
    path: str | Path,
    t_s,
    pw_q_us,
    pw_h_us=None,
    *,
    knee_angle_deg=None,
    quadriceps_force_n=None,
    hamstrings_force_n=None,
    metadata: dict | None = None,
    recorded_pw: bool = False,
) -> Path:
    """Write a SPEC 5 CSV atomically (a temp file renamed into place: never a partial file).

    Refuses any PW outside [0, 420 us] before writing a byte (SPEC 1 safety limit). ``recorded_pw=True``
    writes a recording's PW (up to 1000 us) and marks the file so (metadata ``pw: recorded ...``)."""
    why = not_replaceable(path)
    if why:
        raise ValueError(f"{path}: {why}")
    t = _sample_times(t_s)
    pw_q = np.asarray(pw_q_us, float)
    pw_h = np.zeros_like(t) if pw_h_us is None else np.asarray(pw_h_us, float)
    limit_us = PW_RECORDED_LIMIT_US if recorded_pw else PW_SAFETY_LIMIT_US
    for name, pw in ((PW_Q, pw_q), (PW_H, pw_h)):
        if pw.shape != t.shape:
            raise ValueError(f"{name}: {pw.shape[0] if pw.ndim else 0} values for {t.size} sample times")
        if not np.all(np.isfinite(pw)) or pw.min() < 0 or pw.max() > limit_us:
            raise ValueError(f"{name}: pulse widths must be finite and within [0, {limit_us:g}] us")
    columns = [(TIME, t, "{:.12g}"), (PW_Q, pw_q, "{:.10g}"), (PW_H, pw_h, "{:.10g}")]  # enough digits to read back
    for name, values in ((ANGLE, knee_angle_deg), (FORCE_Q, quadriceps_force_n), (FORCE_H, hamstrings_force_n)):
        if values is not None:
            v = np.asarray(values, float)
            if v.shape != t.shape:
                raise ValueError(f"{name}: {v.size} values for {t.size} sample times")
            columns.append((name, v, _value_format(name, v, t)))
    meta = dict(metadata or {})
    if recorded_pw:
        meta["pw"] = RECORDED_PW_NOTE
    head = _metadata_lines(meta)
    head.append(",".join(c[0] for c in columns))
    row_format = ",".join(fmt for _, _, fmt in columns) + "\n"
    filled = [vals for _, vals, fmt in columns if fmt]  # an empty angle column takes no value
    path = Path(path)
    if path.is_symlink():  # written through, as the commands' outputs are: renamed over, /dev/stdout was replaced
        path = path.resolve()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent if str(path.parent) else ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write("\n".join(head) + "\n")
            for a in range(0, t.size, WRITE_BLOCK_ROWS):
                block = zip(*(v[a:a + WRITE_BLOCK_ROWS].tolist() for v in filled))
                fh.write("".join(row_format.format(*row) for row in block))
        os.chmod(tmp, umask_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
