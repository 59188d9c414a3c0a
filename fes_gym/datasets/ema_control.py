"""The closed-loop trials of the EMA lab's logs (PID, PID-ILC, PID-ES): what the controller saw, did and achieved.

``fes_gym.datasets.ema`` reads a log as a SPEC 5 recording (angle and PW on a 100 Hz grid); this module reads
the same file (its loading and angle quirks are ``ema``'s) for the controller's side, as the lab's
``scripts/control_knee.py`` (``lara-unb/ema_controllers``, branch ``fixingEScontrol``) writes it:

- ``control_lists``: [u, t_s], one row per pass of the control loop (u in [-1, 1]: positive quadriceps);
- ``pid_lists``: [Kp, Ki, Kd, integral of the error, t_s] per loop pass (PID-ES: the gains it tuned);
- ``stim_lists``: [current_q_mA, current_h_mA, pw_q_us, pw_h_us, t_s] per loop pass;
- ``angle_err_lists``: [pitch_deg, error_deg, t_s] per IMU sample (~200 Hz); error = reference - pitch, with the
  reference in force at that sample, so reference = error + pitch there;
- ``gui_lists``: one column per settings event, rows ``GUI_ROWS``; the first column is a placeholder;
- ``esc_lists``: [last ES settings, t_s, Kp_hat, Ki_hat, Kd_hat, jcost]; ``ilc_lists``: [memory, settings, t_s].

Times are seconds since the control node started, except the settings events' (``gui_lists`` row 1: the
computer's clock), so the settings are matched to the trial by their order, not their time; ``ref_lists`` is
not read (its first rows may carry the computer's clock too): the reference of each IMU row is error + pitch.
The controller is on where the loop commands a current on either channel: the lab's code sets the currents
only while its "enable control" setting is on.

Tracking is measured as the lab's own error column: over the IMU samples while the controller was on, the
stale and frozen samples ``ema`` drops left out. In this project's convention (knee angle = 90 - pitch, one
sensor zero for angle and reference) the knee's error, measured - reference, equals the lab's error: a
positive bias is a knee below the reference (too little extension).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fes_gym.datasets import ema
from fes_gym.datasets.ema import EmaFormatError
from fes_gym.model import PW_SAFETY_LIMIT_US

CONTROL_VAR, PID_VAR, ESC_VAR, ILC_VAR = "control_lists", "pid_lists", "esc_lists", "ilc_lists"
CONTROL_ROWS = ("u", "time_s")
PID_ROWS = ("kp", "ki", "kd", "integral_error", "time_s")
# the lab's gui_lists rows (control_knee.py, 2019-06-27 and later), one column per settings event
GUI_ROWS = ("time_s", "enable", "control_sel", "step_time_s", "kp", "ki", "kd", "ilc_alpha", "ilc_beta",
            "ilc_gamma", "es_amplitude", "es_frequency_hz", "es_phase_rad", "channels_sel", "pw_min_q_us",
            "pw_min_h_us", "es_gain", "es_rc")
CLOSED_LOOP = {1: "pid", 2: "pid-ilc", 3: "pid-es"}  # the lab's control_sel of each closed-loop controller
MODE_OF_KIND = {kind: mode for mode, kind in CLOSED_LOOP.items()}


@dataclass
class ClosedLoopLog:
    """One closed-loop trial's controller side (module docstring), every time on the node's clock (s).

    loop_t_s, u, kp, ki, kd, integral: per loop pass, as logged; pw_q_us, pw_h_us, current_q_ma, current_h_ma:
    the stimulation command of each pass (PW delivered only where its current is > 0).
    imu_t_s, pitch_deg, error_deg: every IMU row after the logger's placeholder (what the loop read: the latest
    row at or before each pass); valid: False on the rows ``ema`` drops (stale value, frozen repeats).
    settings: ``GUI_ROWS`` of the settings in force while the controller ran; es_hat: the ES integrators
    (kp, ki, kd) per pass; on: the loop passes with the controller on (one contiguous span).
    """

    path: str
    controller: str
    loop_t_s: np.ndarray
    u: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    integral: np.ndarray
    pw_q_us: np.ndarray
    pw_h_us: np.ndarray
    current_q_ma: np.ndarray
    current_h_ma: np.ndarray
    imu_t_s: np.ndarray
    pitch_deg: np.ndarray
    error_deg: np.ndarray
    valid: np.ndarray
    settings: dict[str, float]
    on: np.ndarray
    es_hat: dict[str, np.ndarray] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def loop_hz(self) -> float:
        """The loop's nominal rate: the lab's ``freq``, which also sets the PID's Ts = 1 / freq (whole Hz)."""
        step = np.diff(self.loop_t_s[self.on])
        return float(round(1.0 / float(np.median(step[step > 0]))))

    @property
    def on_span_s(self) -> tuple[float, float]:
        k = np.flatnonzero(self.on)
        return float(self.loop_t_s[k[0]]), float(self.loop_t_s[k[-1]])

    @property
    def reference_pitch_deg(self) -> np.ndarray:
        """The reference in force at each IMU row (the lab's error is reference - pitch)."""
        return self.error_deg + self.pitch_deg

    def loop_error_deg(self) -> np.ndarray:
        """The error each loop pass read: the latest IMU row at or before its time (0 before the first)."""
        row = np.searchsorted(self.imu_t_s, self.loop_t_s, side="right") - 1
        return np.where(row >= 0, self.error_deg[np.maximum(row, 0)], 0.0)

    @property
    def co_activation(self) -> bool:
        """Whether the lab's co-activation option was on (not logged): a pass on that stimulated both muscles."""
        pw_q, pw_h = self.delivered_pw_us()
        return bool(np.any((pw_q[self.on] > 0) & (pw_h[self.on] > 0)))

    def delivered_pw_us(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.where(self.current_q_ma > 0, self.pw_q_us, 0.0), np.where(self.current_h_ma > 0, self.pw_h_us, 0.0))

    def tracked(self) -> np.ndarray:
        """The IMU rows that count for tracking: valid, within the controller's on span."""
        start, end = self.on_span_s
        return self.valid & (self.imu_t_s >= start) & (self.imu_t_s <= end)


def _rows(mat: dict, name: str, rows: tuple[str, ...], src: Path) -> dict[str, np.ndarray]:
    return dict(zip(rows, ema._table(mat, name, rows, src)))


def _object_rows(mat: dict, name: str, src: Path) -> list[np.ndarray]:
    """A cell-like variable (rows of unequal length, stored as an object array) as a list of float arrays."""
    if name not in mat:
        raise EmaFormatError(f"{src}: variable '{name}' is missing")
    try:
        return [np.atleast_1d(np.asarray(r, dtype=float)) for r in np.asarray(mat[name], dtype=object)]
    except (TypeError, ValueError):
        raise EmaFormatError(f"{src}: variable '{name}' is not a list of numeric rows") from None


def _gui_settings(mat: dict, src: Path, mode: int) -> tuple[dict[str, float], list[str]]:
    """The settings of the last enabling event with the trial's controller (the ones the controller ran with)."""
    try:
        g = np.atleast_2d(np.asarray(mat.get(ema.GUI_VAR), dtype=float))
    except (TypeError, ValueError):
        raise EmaFormatError(f"{src}: variable '{ema.GUI_VAR}' is not a numeric table") from None
    if g.shape[0] != len(GUI_ROWS) and g.shape[1] == len(GUI_ROWS):
        g = g.T
    if g.shape[0] != len(GUI_ROWS):
        raise EmaFormatError(f"{src}: variable '{ema.GUI_VAR}' has shape {g.shape}, expected {len(GUI_ROWS)} rows "
                             "(the lab's settings events, control_knee.py of 2019-06-27 on)")
    enabled = np.flatnonzero((g[1] == 1) & (g[2] == mode))
    if enabled.size == 0:
        raise EmaFormatError(f"{src}: variable '{ema.GUI_VAR}': no settings event enables the controller "
                             f"(control_sel {mode})")
    settings = dict(zip(GUI_ROWS, g[:, enabled[-1]].tolist()))
    notes = []
    if enabled.size > 1 and not np.allclose(g[3:, enabled], g[3:, enabled[-1:]]):
        notes.append(f"settings changed across {enabled.size} enabling events: the last one's are used")
    bad = [k for k, v in settings.items() if not math.isfinite(v)]
    if bad:
        raise EmaFormatError(f"{src}: variable '{ema.GUI_VAR}': setting {bad[0]} is not a finite number")
    return settings, notes


def _imu_rows(mat: dict, src: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """IMU rows after the placeholder, in time order, and which of them ``ema`` keeps as measurements."""
    table = ema._table(mat, ema.ANGLE_VAR, ema.ANGLE_ROWS, src)
    pitch, err, t = table
    keep = np.isfinite(pitch) & np.isfinite(err) & np.isfinite(t)
    keep[0] &= not (t[0] == 0.0 and pitch[0] == 0.0 and err[0] == 0.0)
    pitch, err, t = pitch[keep], err[keep], t[keep]
    order = np.argsort(t, kind="stable")
    pitch, err, t = pitch[order], err[order], t[order]
    t_valid, _, _ = ema._valid_angle(table, src, [])
    valid = np.isin(t, t_valid)
    return t, pitch, err, valid


def _on_span(current_q: np.ndarray, current_h: np.ndarray, src: Path) -> np.ndarray:
    on = (current_q > 0) | (current_h > 0)
    k = np.flatnonzero(on)
    if k.size < 2:
        raise EmaFormatError(f"{src}: variable '{ema.STIM_VAR}': the controller never commands a current: "
                             "not a closed-loop trial that ran")
    span = np.zeros_like(on)
    span[k[0]:k[-1] + 1] = True
    return span


def load(path: str | Path) -> ClosedLoopLog:
    """Read the controller side of one closed-loop EMA log (module docstring)."""
    src = Path(path)
    mat = ema._load_mat(src)
    control = _rows(mat, CONTROL_VAR, CONTROL_ROWS, src)
    n = control["u"].size
    pid = _rows(mat, PID_VAR, PID_ROWS, src)
    stim = _rows(mat, ema.STIM_VAR, ema.STIM_ROWS, src)
    if pid["kp"].size != n or stim["time_s"].size != n:
        raise EmaFormatError(f"{src}: '{CONTROL_VAR}', '{PID_VAR}' and '{ema.STIM_VAR}' must hold one column per "
                             f"loop pass ({n}, {pid['kp'].size}, {stim['time_s'].size})")
    for name, a in (*control.items(), *pid.items()):
        if not np.isfinite(a).all():
            raise EmaFormatError(f"{src}: a loop variable ({name}) holds a non-finite value")
    if np.any(np.diff(control["time_s"]) < 0):
        raise EmaFormatError(f"{src}: variable '{CONTROL_VAR}' time_s goes back")
    stim_log = ema._stim_log(ema._table(mat, ema.STIM_VAR, ema.STIM_ROWS, src), src, [])
    kind, _ = ema.controller_kind(src, mat, stim_log["pw_quadriceps_us"], stim_log["pw_hamstrings_us"])
    if kind not in MODE_OF_KIND:
        raise EmaFormatError(f"{src}: controller '{kind}' is not closed-loop (one of {', '.join(MODE_OF_KIND)})")
    settings, notes = _gui_settings(mat, src, MODE_OF_KIND[kind])
    imu_t, pitch, err, valid = _imu_rows(mat, src)
    es_hat = {}
    if kind == "pid-es":
        esc = _object_rows(mat, ESC_VAR, src)
        if len(esc) < 5 or any(r.size != n for r in esc[2:5]):
            raise EmaFormatError(f"{src}: variable '{ESC_VAR}' must hold Kp_hat, Ki_hat, Kd_hat per loop pass")
        es_hat = {"kp": esc[2], "ki": esc[3], "kd": esc[4]}
    return ClosedLoopLog(
        path=str(src), controller=kind, loop_t_s=control["time_s"], u=control["u"], kp=pid["kp"], ki=pid["ki"],
        kd=pid["kd"], integral=pid["integral_error"], pw_q_us=stim_log["pw_quadriceps_us"],
        pw_h_us=stim_log["pw_hamstrings_us"], current_q_ma=stim_log["current_quadriceps_ma"],
        current_h_ma=stim_log["current_hamstrings_ma"], imu_t_s=imu_t, pitch_deg=pitch, error_deg=err, valid=valid,
        settings=settings, on=_on_span(stim_log["current_quadriceps_ma"], stim_log["current_hamstrings_ma"], src),
        es_hat=es_hat, notes=notes)


def _pw_stats(pw_us: np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(pw_us)), "max_us": float(np.max(pw_us)),
            "stimulated_fraction": float(np.mean(pw_us > 0)),
            "above_limit_fraction": float(np.mean(pw_us > PW_SAFETY_LIMIT_US))}


def tracking(log: ClosedLoopLog) -> dict:
    """The lab's tracking while its controller was on: RMSE and bias (deg; error = reference - pitch, which is
    this project's measured - reference knee angle) over the valid IMU rows, and the delivered PW per muscle
    over the loop passes (median, max, fraction of passes stimulated and above this project's 420 us limit)."""
    rows = log.tracked()
    if rows.sum() < 2:
        raise EmaFormatError(f"{log.path}: fewer than two valid angle samples while the controller was on")
    err = log.error_deg[rows]
    start, end = log.on_span_s
    pw_q, pw_h = log.delivered_pw_us()
    return {"trial": Path(log.path).stem, "controller": log.controller, "on_s": [round(start, 3), round(end, 3)],
            "samples": int(rows.sum()), "rmse_deg": float(np.sqrt(np.mean(err ** 2))), "bias_deg": float(np.mean(err)),
            "loop_hz": log.loop_hz, "pw_quadriceps": _pw_stats(pw_q[log.on]), "pw_hamstrings": _pw_stats(pw_h[log.on]),
            "pw_min_us": {"quadriceps": log.settings["pw_min_q_us"], "hamstrings": log.settings["pw_min_h_us"]}}
