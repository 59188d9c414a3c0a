"""Knee-FES logs of the EMA lab (``lara-unb/ema_controllers``, MATLAB .mat) as SPEC 5 recordings.

Command line::

    python -m fes_gym.datasets.ema FILE.mat --out REC.csv [--frequency-hz 50]

The log holds (``scipy.io.loadmat(path, squeeze_me=True)``; tables may be stored either way round):

- ``angle_err_lists``: rows [shank pitch (deg), tracking error (deg), time (s)], about 200 Hz, jittered;
- ``stim_lists``: rows [current quadriceps (mA), current hamstrings (mA), PW quadriceps (us),
  PW hamstrings (us), time (s)], the command logged at the control-loop rate, not at each pulse;
- ``gui_lists`` (optional): one column per settings event; row 3 is the controller mode
  (0 open loop, 1 PID, 2 PID+ILC, 3 PID+ES, 4 recruitment curve: read off the lab's own file names).

What ``load`` makes of it (each step is said in the recording's ``notes``):

- knee angle (SPEC 1) = 90 - pitch; the IMU's zero is not exactly the vertical and is left to identification;
- the first row (time 0, all zero) is a placeholder and is dropped; so is a leading run of one value in the
  first 1.5 s that ends in a jump (the previous trial's last value, still in the IMU's buffer), and every
  repeat within a run of one value longer than 50 ms (a frozen sensor: the repeats are not measurements);
- time starts at the first valid angle sample (its log time is ``log_time_origin_s``); the angle is linearly
  interpolated onto a uniform 100 Hz grid; every interval longer than 50 ms without a valid sample is listed
  in ``angle_gaps_s`` (and printed by the command): it is bridged by a straight line, not measured;
- pulses at ``k / frequency_hz`` from time 0 (the lab's stimulator: 50 Hz, from its configuration file, not
  logged); each pulse carries the command in force at its time, 0 while that channel's current is 0 (the log
  keeps a PW there that was not delivered); each sample holds the PW of the last pulse at or before it, which
  is exactly what the simulator reads back (SPEC 1-2);
- PW is taken as recorded, up to 1000 us (SPEC 1): the lab commands up to 500 us, above this project's 420 us
  delivery limit; such a recording is for simulation and diagnosis, never a pattern to deliver.

A log that cannot be a measurement is refused in one line naming the file, the variable and row, and the first
bad sample: a pitch whose knee angle lies outside the physical range (``fes_gym.model.limits``; a non-finite
pitch is a gap, dropped as above), a current outside 0-150 mA, a PW outside 0-1000 us, a non-finite stimulation
value, stimulation times that go back.
"""

from __future__ import annotations

import json
import os
import re
import stat
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.io

from fes_gym.cli.common import ArgumentParser, Outputs, run
from fes_gym.errors import InputError
from fes_gym.io import Protocol, unreadable, write_protocol
from fes_gym.model import FREQUENCY_RANGE_HZ, PW_RECORDED_LIMIT_US
from fes_gym.model.limits import CURRENT_NOTE, CURRENT_RANGE_MA, KNEE_ANGLE_RANGE_DEG, check_range

SAMPLE_DT_S = 0.01  # SPEC 5: 100 Hz as in the paper
GAP_S = 0.05  # longer intervals without a valid angle sample are reported
FROZEN_S = 0.05  # a run of one identical value longer than this is a frozen sensor
STALE_WINDOW_S = 1.5  # the previous trial's value lasted up to 1.03 s into a log of this session
STALE_JUMP_DEG = 0.05  # ~40 quanta of the IMU (0.00115 deg): the stale value ends in a jump, not a drift
DEFAULT_FREQUENCY_HZ = 50.0  # the lab's configuration file (not logged)
MAX_LOG_S = 86400.0  # a trial is minutes; a day at 100 Hz is 8.6 million samples (plausible bound)
# the pitches whose knee angle (90 - pitch) lies in the physical range
PITCH_RANGE_DEG = (90.0 - KNEE_ANGLE_RANGE_DEG[1], 90.0 - KNEE_ANGLE_RANGE_DEG[0])
PITCH_NOTE = f"knee angle = 90 - pitch in [{KNEE_ANGLE_RANGE_DEG[0]:g}, {KNEE_ANGLE_RANGE_DEG[1]:g}] deg"

ANGLE_VAR = "angle_err_lists"
STIM_VAR = "stim_lists"
GUI_VAR = "gui_lists"
ANGLE_ROWS = ("pitch_deg", "error_deg", "time_s")
STIM_ROWS = ("current_quadriceps_ma", "current_hamstrings_ma", "pw_quadriceps_us", "pw_hamstrings_us", "time_s")
GUI_MODE_ROW = 2
CONTROLLER_BY_MODE = {0: "openloop", 1: "pid", 2: "pid-ilc", 3: "pid-es", 4: "rc"}
_KIND_IN_NAME = re.compile(r"_(rc-quadriceps|rc-hamstrings|openloop|pid-ilc|pid-es|pid)$")
_MODE_IN_LAB_NAME = re.compile(r"_L_(\d)_")  # the lab's own names: test_noCA_L_<mode>_<date time>.mat


class EmaFormatError(ValueError):
    """A log that cannot be read as this lab's format; the message is one line naming file and variable."""


@dataclass
class EmaRecording(Protocol):
    """A SPEC 5 recording read from an EMA log (``Protocol`` fields) and what the reader found on the way.

    angle_gaps_s: [start, end] (s, recording time) of each interval > 50 ms without a valid angle sample;
        the angle there is a straight line between the samples either side.
    frozen_s: [start, end] of each run of one repeated value > 50 ms (its repeats were dropped).
    notes: one sentence per thing the reader did to the log (placeholder, stale value, undelivered PW ...).
    current_ma: muscle -> the current (mA) of the pulse in force at each sample (0: none yet, or none delivered),
        as the PW is held: a current that changes within the trial is kept sample by sample.
    """

    angle_gaps_s: list[list[float]] = field(default_factory=list)
    frozen_s: list[list[float]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    current_ma: dict[str, np.ndarray] = field(default_factory=dict)

    def angle_measured(self) -> np.ndarray:
        """True at each sample that lies outside every reported gap (its angle is interpolated between
        samples at most 50 ms apart)."""
        ok = np.ones(self.t_s.size, bool)
        for start, end in self.angle_gaps_s:
            ok &= ~((self.t_s > start) & (self.t_s < end))
        return ok


def _load_mat(path: Path, names: tuple[str, ...] | None = None) -> dict:
    """The file's variables (only ``names`` when given: a lab log may hold other long tables)."""
    try:
        regular = stat.S_ISREG(os.stat(path).st_mode)
    except OSError as exc:  # missing, a symlink loop, a folder that cannot be searched
        raise EmaFormatError(unreadable(path, exc)) from None
    if not regular:
        raise EmaFormatError(f"{path}: not a regular file")
    try:
        return scipy.io.loadmat(path, squeeze_me=True, variable_names=names)
    except Exception as exc:  # scipy raises ValueError, MatReadError, TypeError ... on a file that is not a .mat
        why = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        raise EmaFormatError(f"{path}: not a readable MATLAB .mat file ({why})") from None


def _table(mat: dict, name: str, rows: tuple[str, ...], src: Path) -> np.ndarray:
    """The variable as a float array of shape (len(rows), n), transposed if stored the other way round."""
    if name not in mat:
        raise EmaFormatError(f"{src}: variable '{name}' is missing (expected rows {', '.join(rows)})")
    if np.iscomplexobj(mat[name]):  # a cast to float drops the imaginary part with only a numpy warning
        raise EmaFormatError(f"{src}: variable '{name}' holds complex numbers, not a log's real values")
    try:
        a = np.asarray(mat[name], dtype=float)
    except (TypeError, ValueError):
        raise EmaFormatError(f"{src}: variable '{name}' is not a numeric table "
                             f"(expected rows {', '.join(rows)})") from None
    if a.size == 0:
        raise EmaFormatError(f"{src}: variable '{name}' holds no samples: an empty trial")
    if a.ndim == 1 and a.size == len(rows):  # one sample, squeezed by loadmat
        a = a[:, None]
    if a.ndim == 2 and a.shape[0] != len(rows) and a.shape[1] == len(rows):
        a = a.T
    if a.ndim != 2 or a.shape[0] != len(rows):
        raise EmaFormatError(f"{src}: variable '{name}' has shape {a.shape}, expected {len(rows)} rows "
                             f"({', '.join(rows)}) by samples")
    if a.shape[1] < 2:
        raise EmaFormatError(f"{src}: variable '{name}' holds {a.shape[1]} samples: an empty trial")
    return a


def _check_samples(what: str, values: np.ndarray, bounds: tuple[float, float], unit: str, note: str = "",
                   gaps: np.ndarray | None = None) -> None:
    """Refuse the first sample of ``values`` outside ``bounds`` (NaN included) as ``check_range`` words it:
    ``WHAT, sample K = VALUE: must be in [LO, HI] UNIT (NOTE)``; ``gaps`` marks samples the reader drops as no
    measurement, not judged."""
    outside = ~((values >= bounds[0]) & (values <= bounds[1]))
    bad = np.flatnonzero(outside if gaps is None else outside & ~gaps)
    if bad.size:
        try:
            check_range(f"{what}, sample {bad[0] + 1}", float(values[bad[0]]), bounds, unit, note)
        except InputError as exc:
            raise EmaFormatError(str(exc)) from None


def _runs(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last index of each maximal run of identical consecutive values (arrays: a noisy angle changes at
    nearly every sample, and 10 hours at 200 Hz of index pairs as Python tuples took a gigabyte)."""
    change = np.flatnonzero(np.diff(values) != 0)
    return np.concatenate(([0], change + 1)), np.concatenate((change, [values.size - 1]))


def _valid_angle(table: np.ndarray, src: Path, notes: list[str]) -> tuple[np.ndarray, np.ndarray, list[list[float]]]:
    """Log times and pitch of the samples that are measurements; frozen runs as [start, end] log times."""
    pitch, t = table[0], table[2]
    _check_samples(f"{src}: variable '{ANGLE_VAR}' pitch_deg", pitch, PITCH_RANGE_DEG, "deg", PITCH_NOTE,
                   gaps=~np.isfinite(pitch))
    keep = np.isfinite(pitch) & np.isfinite(t)
    if (~keep).any():
        notes.append(f"{int((~keep).sum())} angle samples with a non-finite value or time dropped")
    if keep[0] and t[0] == 0.0 and pitch[0] == 0.0 and table[1, 0] == 0.0:
        keep[0] = False
        notes.append("first angle row (time 0, all zero) is the logger's placeholder: dropped")
    t, pitch = t[keep], pitch[keep]
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        mono = np.concatenate(([True], t[1:] > np.maximum.accumulate(t)[:-1]))
        notes.append(f"{int((~mono).sum())} angle samples not after the previous time dropped")
        t, pitch = t[mono], pitch[mono]
    if t.size < 2:
        raise EmaFormatError(f"{src}: variable '{ANGLE_VAR}' holds fewer than two angle samples after the placeholder")
    step = float(np.median(np.diff(t)))
    if step > GAP_S:  # every interval a gap: a line per gap, and a recording of straight lines
        raise EmaFormatError(f"{src}: variable '{ANGLE_VAR}' time_s: angle samples every {step:g} s (median), more "
                             f"than {GAP_S:g} s apart: not the IMU's 200 Hz log (times in ms?)")
    starts, ends = _runs(pitch)
    last = int(ends[0])
    if last + 1 < t.size and t[last] - t[0] <= STALE_WINDOW_S and abs(pitch[last + 1] - pitch[last]) > STALE_JUMP_DEG:
        notes.append(f"leading value {pitch[0]:.4f} deg held for {last + 1} samples up to log time "
                     f"{t[last]:.3f} s, then a jump: the previous trial's last value, dropped")
        t, pitch = t[last + 1:], pitch[last + 1:]
        starts, ends = _runs(pitch)
    long_run = t[ends] - t[starts] > FROZEN_S
    repeat = np.repeat(long_run, ends - starts + 1)  # per sample: in a frozen run ...
    repeat[starts] = False  # ... after its first sample, the one measurement it holds
    keep = ~repeat
    frozen = [[a, b] for a, b in zip(t[starts[long_run]].tolist(), t[ends[long_run]].tolist())]
    if frozen:
        notes.append(f"{len(frozen)} frozen stretches (one value repeated > {FROZEN_S * 1e3:g} ms, longest "
                     f"{max(b - a for a, b in frozen) * 1e3:.0f} ms): repeats dropped, listed in frozen_s")
    if keep.sum() < 2:
        raise EmaFormatError(f"{src}: variable '{ANGLE_VAR}' holds fewer than two changing angle samples")
    return t[keep], pitch[keep], frozen


def _stim_log(table: np.ndarray, src: Path, notes: list[str]) -> dict[str, np.ndarray]:
    log = dict(zip(STIM_ROWS, table))
    for r, name in enumerate(STIM_ROWS):
        bad = np.flatnonzero(~np.isfinite(table[r]))
        if bad.size:
            raise EmaFormatError(f"{src}: variable '{STIM_VAR}' row {r + 1} ({name}), sample {bad[0] + 1}: "
                                 "not a finite number")
    for name in STIM_ROWS[:2]:
        _check_samples(f"{src}: variable '{STIM_VAR}' {name}", log[name], CURRENT_RANGE_MA, "mA", CURRENT_NOTE)
    for name in STIM_ROWS[2:4]:
        bad = np.flatnonzero(log[name] < 0)
        if bad.size:
            raise EmaFormatError(f"{src}: variable '{STIM_VAR}' {name}, sample {bad[0] + 1}: "
                                 f"negative value {log[name][bad[0]]:g}")
    for name in STIM_ROWS[2:4]:
        bad = np.flatnonzero(log[name] > PW_RECORDED_LIMIT_US)
        if bad.size:
            raise EmaFormatError(f"{src}: variable '{STIM_VAR}' {name}, sample {bad[0] + 1}: {log[name][bad[0]]:g} us "
                                 f"exceeds the {PW_RECORDED_LIMIT_US:g} us a recording may hold (SPEC 1)")
    back = np.flatnonzero(np.diff(log["time_s"]) < 0)
    if back.size:
        raise EmaFormatError(f"{src}: variable '{STIM_VAR}' time_s, sample {back[0] + 2}: "
                             f"{log['time_s'][back[0] + 1]:g} s is before the previous sample")
    for muscle, pw, current in (("quadriceps", log["pw_quadriceps_us"], log["current_quadriceps_ma"]),
                                ("hamstrings", log["pw_hamstrings_us"], log["current_hamstrings_ma"])):
        idle = int(((pw > 0) & (current == 0)).sum())
        if idle:
            notes.append(f"{muscle}: {idle} logged commands with PW > 0 while the current was 0 (not delivered): 0")
    return log


def pulse_pw_us(t_grid_s: np.ndarray, log_t_s: np.ndarray, pw_us: np.ndarray, current_ma: np.ndarray,
                frequency_hz: float) -> np.ndarray:
    """PW at each sample of a uniform grid: pulses at t_grid[0] + k/f carry the command in force at their time
    (0 while the current is 0), and each sample holds the last pulse at or before it (how the simulator reads)."""
    dt = t_grid_s[1] - t_grid_s[0]
    span = t_grid_s[-1] - t_grid_s[0]
    t_pulse = t_grid_s[0] + np.arange(int(np.floor(span * frequency_hz + 1e-9)) + 1) / frequency_hz
    row = np.searchsorted(log_t_s, t_pulse, side="right") - 1
    delivered = np.where(current_ma > 0, pw_us, 0.0)
    pulse_pw = np.where(row >= 0, delivered[np.maximum(row, 0)], 0.0)
    sample = np.floor((t_pulse - t_grid_s[0]) / dt + 1e-9).astype(np.int64)
    has_pulse = np.zeros(t_grid_s.size, bool)
    has_pulse[sample] = True
    out = np.zeros(t_grid_s.size)
    out[sample] = pulse_pw
    last = np.maximum.accumulate(np.where(has_pulse, np.arange(t_grid_s.size), 0))
    return out[last]


def _gui_mode(mat: dict) -> int | None:
    gui = mat.get(GUI_VAR)
    try:
        g = np.atleast_2d(np.asarray(gui, dtype=float))
    except (TypeError, ValueError):
        return None
    if g.shape[0] <= GUI_MODE_ROW and g.shape[1] > GUI_MODE_ROW:
        g = g.T
    if g.ndim != 2 or g.shape[0] <= GUI_MODE_ROW or not np.isfinite(g[GUI_MODE_ROW, -1]):
        return None
    return int(g[GUI_MODE_ROW, -1])


def controller_kind(path: Path, mat: dict, pw_q_us: np.ndarray, pw_h_us: np.ndarray) -> tuple[str, str]:
    """The controller that made the stimulation and where that was read: this project's file names
    (DATE_HHMMSS_KIND.mat), else the log's settings, else the lab's own file names (test_noCA_L_<mode>_...)."""
    named = _KIND_IN_NAME.search(path.stem)
    if named:
        return named.group(1), "file name"
    mode, source = _gui_mode(mat), f"'{GUI_VAR}' mode"
    if mode is None:
        lab = _MODE_IN_LAB_NAME.search(path.name)
        mode, source = (int(lab.group(1)), "the lab's file name") if lab else (None, "")
    kind = CONTROLLER_BY_MODE.get(mode, "unknown") if mode is not None else "unknown"
    if kind == "rc" and (pw_q_us.max() > 0) != (pw_h_us.max() > 0):
        kind = "rc-quadriceps" if pw_q_us.max() > 0 else "rc-hamstrings"
    return kind, source or "nowhere (no kind in the file name, no usable settings)"


def _currents_ma(current: np.ndarray) -> str:
    levels = np.unique(current[current > 0])
    if levels.size == 0:
        return "0"
    text = ", ".join(f"{c:g}" for c in levels)
    return text + " (changed during the trial)" if levels.size > 1 else text


def _spans(spans: list[list[float]]) -> str:
    return json.dumps([[round(a, 3), round(b, 3)] for a, b in spans])


def _grid(t_angle: np.ndarray, t_stim: np.ndarray, notes: list[str]) -> np.ndarray:
    if t_stim[0] >= t_angle[-1]:  # its pulses would all fall after the recording: "no stimulation", exit 0
        raise EmaFormatError(f"the stimulation log (log times {t_stim[0]:g} to {t_stim[-1]:g} s) starts after the "
                             f"angle log ends ({t_angle[0]:g} to {t_angle[-1]:g} s): the logs never overlap")
    end = min(t_angle[-1], t_stim[-1])
    if not end - t_angle[0] <= MAX_LOG_S:  # before the grid is allocated (a time of 1e300 s in a log)
        raise EmaFormatError(f"the logs span {end - t_angle[0]:g} s (log times {t_angle[0]:g} to {end:g} s): a "
                             f"trial's log is not longer than {MAX_LOG_S:g} s (a day)")
    if t_angle[-1] - end > 0.1:
        notes.append(f"stimulation log ends {t_angle[-1] - end:.2f} s before the angle log: recording cut there")
    n = int(np.floor((end - t_angle[0]) / SAMPLE_DT_S + 1e-9)) + 1
    if n < 2:
        raise EmaFormatError("angle and stimulation logs overlap for less than two samples")
    return t_angle[0] + np.arange(n) * SAMPLE_DT_S


def load(path: str | Path, frequency_hz: float = DEFAULT_FREQUENCY_HZ) -> EmaRecording:
    """Read one EMA .mat log as a SPEC 5 recording at 100 Hz (see the module docstring for each step)."""
    src = Path(path)
    frequency_hz = check_range("stimulation frequency_hz", frequency_hz, FREQUENCY_RANGE_HZ, "Hz", "SPEC 1")
    mat = _load_mat(src, (ANGLE_VAR, STIM_VAR, GUI_VAR))
    notes: list[str] = []
    # the raw angle table is let go once read: at 200 Hz it is the largest thing the reader holds
    t_angle, pitch, frozen = _valid_angle(_table(mat, ANGLE_VAR, ANGLE_ROWS, src), src, notes)
    del mat[ANGLE_VAR]
    stim = _stim_log(_table(mat, STIM_VAR, STIM_ROWS, src), src, notes)
    try:
        t_log = _grid(t_angle, stim["time_s"], notes)
    except EmaFormatError as exc:
        raise EmaFormatError(f"{src}: {exc}") from None
    pw = {m: pulse_pw_us(t_log, stim["time_s"], stim[f"pw_{m}_us"], stim[f"current_{m}_ma"], frequency_hz)
          for m in ("quadriceps", "hamstrings")}
    # each pulse's current, held as its PW is (the same rule: the command in force at the pulse, 0 when none)
    current = {m: pulse_pw_us(t_log, stim["time_s"], stim[f"current_{m}_ma"], stim[f"current_{m}_ma"], frequency_hz)
               for m in ("quadriceps", "hamstrings")}
    early = (stim["time_s"] < t_angle[0]) & (((stim["pw_quadriceps_us"] > 0) & (stim["current_quadriceps_ma"] > 0))
                                             | ((stim["pw_hamstrings_us"] > 0) & (stim["current_hamstrings_ma"] > 0)))
    if early.any():
        notes.append("stimulation was delivered before the first valid angle sample: the leg may not start at rest")
    if max(pw["quadriceps"].max(), pw["hamstrings"].max()) == 0:
        notes.append("no stimulation delivered in this trial")
    origin = float(t_log[0])
    t = np.round(t_log - origin, 9)
    gaps = [[float(t_angle[i] - origin), float(t_angle[i + 1] - origin)]
            for i in np.flatnonzero(np.diff(t_angle) > GAP_S).tolist()]
    frozen_rec = [[a - origin, b - origin] for a, b in frozen]
    kind, kind_source = controller_kind(src, mat, pw["quadriceps"], pw["hamstrings"])
    metadata = {
        "frequency_hz": f"{frequency_hz:g}",
        "frequency_source": "lab configuration file, not logged" if frequency_hz == DEFAULT_FREQUENCY_HZ else "given",
        "controller": kind,
        "controller_source": kind_source,
        "current_quadriceps_ma": _currents_ma(stim["current_quadriceps_ma"]),
        "current_hamstrings_ma": _currents_ma(stim["current_hamstrings_ma"]),
        "source_file": src.name,
        "log_time_origin_s": f"{origin:.4f}",
        "angle_convention": "knee_angle_deg = 90 - logged shank pitch (deg); sensor zero not corrected",
        "angle_gaps_s": _spans(gaps),
        "angle_frozen_s": _spans(frozen_rec),
        "notes": "read by fes_gym.datasets.ema; " + "; ".join(notes) if notes else "read by fes_gym.datasets.ema",
    }
    return EmaRecording(t_s=t, pw_q_us=pw["quadriceps"], pw_h_us=pw["hamstrings"],
                        knee_angle_deg=90.0 - np.interp(t_log, t_angle, pitch), metadata=metadata, path=str(src),
                        recorded_pw=True,
                        angle_gaps_s=gaps, frozen_s=frozen_rec, notes=notes, current_ma=current)


def write(rec: EmaRecording, out: str | Path) -> Path:
    """Write the recording as a SPEC 5 CSV, atomically (the only place this reader writes)."""
    return write_protocol(out, rec.t_s, rec.pw_q_us, rec.pw_h_us, knee_angle_deg=rec.knee_angle_deg,
                          metadata=rec.metadata, recorded_pw=True)


def main(argv=None) -> int:
    parser = ArgumentParser(prog="python -m fes_gym.datasets.ema",
                            description="Convert an EMA lab knee-FES log (.mat) to a SPEC 5 recording CSV at 100 Hz.")
    parser.add_argument("log", help="the lab's .mat file (angle_err_lists, stim_lists[, gui_lists])")
    parser.add_argument("--out", required=True, help="output SPEC 5 CSV")
    parser.add_argument("--frequency-hz", type=float, default=DEFAULT_FREQUENCY_HZ,
                        help="stimulation frequency, 10-100 Hz (default 50: the lab's configuration, not logged)")
    args = parser.parse_args(argv)
    with Outputs(inputs=[args.log]) as outputs:
        out_tmp = outputs.file(args.out, "--out")
        rec = load(args.log, args.frequency_hz)
        for a, b in rec.angle_gaps_s:
            print(f"{args.log}: angle gap of {(b - a) * 1e3:.0f} ms at {a:.2f}-{b:.2f} s: bridged by a straight "
                  "line, listed in '# angle_gaps_s'", file=sys.stderr)
        write(rec, out_tmp)
    print(f"{args.out}: {rec.t_s.size} samples, {rec.t_s[-1]:g} s, {rec.metadata['controller']}, knee angle "
          f"{rec.knee_angle_deg.min():.1f} to {rec.knee_angle_deg.max():.1f} deg, {len(rec.angle_gaps_s)} angle gaps")
    return 0


if __name__ == "__main__":
    sys.exit(run(main, prog="python -m fes_gym.datasets.ema"))
