"""Closed-loop validation of a session's twin: the lab's own controller replayed on the identified leg.

Command line::

    python -m fes_gym.realdata.twin FOLDER --out DIR [--models DIR] [--no-plan-residual] [--template S6L]
                                    [--frequency-hz 50]

FOLDER holds one session's EMA logs, as for ``python -m fes_gym.realdata``. The twin of each closed-loop trial
(PID, PID-ILC, PID-ES) is the leg identified on the session's opening recruitment-curve trials
(``fes_gym.identify``), with the quadriceps capacity and delay the session's forecast gives that trial (the rule of
``fes_gym.realdata.session``: a trend in the charge delivered so far and the median delay, taught by the earlier
trials; the diagnosis is not run), at the trial's currents, with the identified sensor zero.

The replay runs the lab's controller (``agents.ema_controllers``: gains and settings from the trial's log, the
lab's loop passes at their logged times, Ts = 1 / loop rate) in closed loop on the twin: each pass reads the
twin's angle at the latest valid IMU sample of the log before it (the log's sampling, gaps and frozen stretches)
against the reference the lab's code had at that sample, and its command reaches each muscle after that muscle's
delay, pulse by pulse at the stimulation frequency (50 Hz: the lab's configuration). The PW is the lab's map,
up to 500 us: a replay of what the lab delivered (SPEC 1's recorded PW), never a pattern this project proposes.

Compared with what happened, over the controller's on span: the replayed knee angle against the real one at the
valid IMU samples (NRMSD, Eq. 19 over the real range), the replayed signed PW (quadriceps - hamstrings) against
the delivered one per loop pass (NRMSD), the replayed tracking RMSE against the real one (the lab's error
column). Before the replay, the logged error sequence run through the controller offline must reproduce the
logged u (``offline_max_abs_u_diff``): the check that the controller is the lab's.

Our controllers on the same twins (``fes_gym.realdata.twin_control``): MPC, and PPO-int, SAC and SAC-res from
``--models`` (default: the checkout's results/models; SAC-res's feedforward is planned on each trial's reference,
seconds a trial, unless ``--no-plan-residual``), each tracking the trial's recorded reference through the identified
sensor, at PW <= 420 us: ``learned`` in twin.json, beside ``real_rmse_deg``.

Writes ``twin.json`` (SPEC 8), ``README.md`` and one figure per trial into DIR.
"""

from __future__ import annotations

import argparse
import bisect
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from agents.ema_controllers import LabController, LabSettings, settled_settings  # noqa: E402
from fes_gym.cli.common import Outputs, UsageError, input_folder, run  # noqa: E402
from fes_gym.criteria import nrmsd  # noqa: E402
from fes_gym.datasets import ema, ema_control  # noqa: E402
from fes_gym.identify import identify, leg_with  # noqa: E402
from fes_gym.io import json_text
from fes_gym.model import PW_RECORDED_LIMIT_US, PW_SAFETY_LIMIT_US  # noqa: E402
from fes_gym.realdata import twin_control  # noqa: E402
from fes_gym.realdata.report import median_known, write_output  # noqa: E402
from fes_gym.realdata.session import (  # noqa: E402
    MIN_RECRUITMENT,
    Model,
    Walk,
    load_session,
    opening_curves,
    quadriceps_charge_mc,
    quadriceps_current_ma,
    refit_state,
    refuse_output_in_input,
    session_parser,
    skip_reason,
)
from fes_gym.simulator import Stepper  # noqa: E402
from fes_gym.synthesis.runtime import single_threaded  # noqa: E402

SIM_DT_S = 0.005  # twin step: a quarter of the 50 Hz pulse period, finer than the IMU's ~5 ms
SETTLE_S = 1.0  # the twin starts at rest this long before the controller is switched on
PITCH_ZERO_DEG = 90.0  # knee angle = 90 - the logged shank pitch (fes_gym.datasets.ema)
RATIO_BAND = (0.75, 1.33)  # issue 33's target: replay RMSE / real RMSE within it on >= 75 % of the trials
RATIO_SHARE = 0.75
ANGLE_NRMSD_TARGET_PCT = 20.0
LEARNED = twin_control.CONTROLLERS
LEARNED_RATIO_TARGET = 0.5  # issue 33's target for our best controller: median learned / real RMSE at most this
MODELS_DIR = Path(__file__).resolve().parents[2] / "results" / "models"


@dataclass
class Replay:
    """One closed-loop replay on the twin. u, pw_q_us, pw_h_us: per loop pass (0 outside the replayed span);
    twin_knee_deg: the twin's knee angle at each IMU row (as the sensor reads it; NaN outside the span)."""

    u: np.ndarray
    pw_q_us: np.ndarray
    pw_h_us: np.ndarray
    twin_knee_deg: np.ndarray


def session_twins(recs: list[ema.EmaRecording], template: str, progress
                  ) -> tuple[object, dict[str, tuple[float, float]]]:
    """Identify the leg on the opening recruitment curves; per later trial, the capacity factor and quadriceps
    delay (s) the session's forecast gives it (``session.walk_trial``'s rule: the trend and the median delay the
    earlier trials taught, charge counted for every trial, skipped ones included)."""
    n_rc = opening_curves(recs)
    progress(f"identifying the leg on the first {n_rc} trials (recruitment curves)")
    ident = identify(recs[:n_rc], template=template, progress=progress)
    model = Model(ident)
    walk = Walk(charge_mc=sum(quadriceps_charge_mc(r) for r in recs[:n_rc]))
    state = {}
    for rec in recs[n_rc:]:
        if skip_reason(rec) is None:
            current = quadriceps_current_ma(rec)
            capacity = walk.forecast(current)
            state[Path(rec.path).stem] = capacity, walk.forecast_delay_s("forecast", model.identified_delay_s)
            if (rec.pw_q_us > 0).any() and model.peak_recruitment(rec) >= MIN_RECRUITMENT:
                refit, refit_delay_s, _ = refit_state(model, rec, capacity)
                walk.learn(current, {"forecast": refit}, {"forecast": refit_delay_s})
        walk.charge_mc += quadriceps_charge_mc(rec)
    return ident, state


def _current_ma(current: np.ndarray) -> float | None:
    on = current[current > 0]
    return float(np.median(on)) if on.size else None


def twin_leg(ident, capacity: float, log: ema_control.ClosedLoopLog, delay_s: float | None = None):
    """The identified leg with the trial's capacity and quadriceps delay (None: the identified one), at the trial's
    currents; its PW limit raised to a recording's (the lab's 500 us are replayed as recorded), its delays kept in
    ``delays_s`` for the replay."""
    leg = leg_with(ident.leg, Model(ident).values(capacity, delay_s), ident.reference_current_ma)
    leg = leg.at_currents({"quadriceps": _current_ma(log.current_q_ma), "hamstrings": _current_ma(log.current_h_ma)})
    return replace(leg, pw_max_us=PW_RECORDED_LIMIT_US)


class _Twin:
    """The twin stepped every SIM_DT_S from rest at ``t0_s`` (log clock), each muscle's command delayed."""

    def __init__(self, leg, t0_s: float):
        self.delays_s = (leg.quadriceps.delay_s, leg.hamstrings.delay_s)
        bare = replace(leg, quadriceps=replace(leg.quadriceps, delay_s=0.0),
                       hamstrings=replace(leg.hamstrings, delay_s=0.0))
        self.stepper = Stepper(bare, control_dt_s=SIM_DT_S)
        self.offset_deg = leg.sensor_offset_deg
        self.t0_s = t0_s
        self.knee_deg = [self.stepper.state.theta_deg]  # at t0 + j SIM_DT_S
        self.command_t_s: list[float] = []  # log time of each pass
        self.command_pw_us: list[tuple[float, float]] = []  # (quadriceps, hamstrings) PW of each pass

    @property
    def t_s(self) -> float:
        return self.t0_s + (len(self.knee_deg) - 1) * SIM_DT_S

    def sensor_knee_deg(self, t_s: float) -> float:
        """The knee angle as the sensor reads it at a time already simulated."""
        if len(self.knee_deg) == 1:
            return self.knee_deg[0] + self.offset_deg
        x = min(max((t_s - self.t0_s) / SIM_DT_S, 0.0), len(self.knee_deg) - 1.0)
        j = min(int(x), len(self.knee_deg) - 2)
        return self.knee_deg[j] + (x - j) * (self.knee_deg[j + 1] - self.knee_deg[j]) + self.offset_deg

    def command(self, t_s: float, pw_q_us: float, pw_h_us: float) -> None:
        self.command_t_s.append(t_s)
        self.command_pw_us.append((pw_q_us, pw_h_us))

    def _pw_at(self, t_s: float, muscle: int) -> float:
        """The PW of ``muscle`` (0 quadriceps, 1 hamstrings) arriving at t_s: the last command its delay ago."""
        k = bisect.bisect_right(self.command_t_s, t_s - self.delays_s[muscle]) - 1
        return self.command_pw_us[k][muscle] if k >= 0 else 0.0

    def step(self) -> None:
        t = self.t_s
        self.stepper.step(self._pw_at(t, 0), self._pw_at(t, 1))
        self.knee_deg.append(self.stepper.state.theta_deg)


def replay(leg, log: ema_control.ClosedLoopLog, settings: LabSettings | None = None) -> Replay:
    """The lab's controller (``settings``, default the log's) in closed loop on the twin (module docstring), from
    SETTLE_S before it was switched on to its last pass on."""
    k_on = np.flatnonzero(log.on)
    t0 = max(float(log.loop_t_s[k_on[0]]) - SETTLE_S, float(log.loop_t_s[0]))
    passes = np.flatnonzero((log.loop_t_s >= t0) & (np.arange(log.loop_t_s.size) <= k_on[-1]))
    rows = np.flatnonzero(log.valid)
    imu_t, ref = log.imu_t_s[rows], log.reference_pitch_deg[rows]
    ctrl = LabController(settings or LabSettings.from_log(log))
    twin = _Twin(leg, t0)
    out = Replay(np.zeros(log.u.size), np.zeros(log.u.size), np.zeros(log.u.size), np.full(log.imu_t_s.size, np.nan))
    for k in passes:
        t = float(log.loop_t_s[k])
        while twin.t_s < t:
            twin.step()
        i = int(np.searchsorted(imu_t, t, side="right")) - 1
        error = float(ref[i] - (PITCH_ZERO_DEG - twin.sensor_knee_deg(imu_t[i]))) if i >= 0 else 0.0
        u = ctrl.step(error, t, bool(log.on[k]))
        pw_q, pw_h = ctrl.pw_us(u)
        pw_q, pw_h = pw_q * (log.current_q_ma[k] > 0), pw_h * (log.current_h_ma[k] > 0)
        twin.command(t, pw_q, pw_h)
        out.u[k], out.pw_q_us[k], out.pw_h_us[k] = u, pw_q, pw_h
    span = (log.imu_t_s >= t0) & (log.imu_t_s <= twin.t_s)
    out.twin_knee_deg[span] = [twin.sensor_knee_deg(t) for t in log.imu_t_s[span]]
    return out


def _pw_stats(pw_us: np.ndarray) -> dict[str, float]:
    return {"median_us": round(float(np.median(pw_us)), 1), "max_us": round(float(np.max(pw_us)), 1),
            "above_limit_fraction": round(float(np.mean(pw_us > PW_SAFETY_LIMIT_US)), 4)}


def replay_metrics(log: ema_control.ClosedLoopLog, rep: Replay) -> dict[str, float]:
    """A replay against what happened, over the on span: tracking RMSE and bias (deg), RMSE / real RMSE,
    NRMSD of the knee angle (valid IMU rows) and of the signed PW (loop passes) against the real ones (%)."""
    rows = log.tracked()
    real_knee = PITCH_ZERO_DEG - log.pitch_deg[rows]
    twin_knee = rep.twin_knee_deg[rows]
    replay_error = log.error_deg[rows] + twin_knee - real_knee  # reference - the twin's pitch
    real_error = log.error_deg[rows]
    pw_q, pw_h = log.delivered_pw_us()
    rmse = float(np.sqrt(np.mean(replay_error ** 2)))
    real_rmse = float(np.sqrt(np.mean(real_error ** 2)))
    return {"replay_rmse_deg": round(rmse, 3), "replay_bias_deg": round(float(np.mean(replay_error)), 3),
            "rmse_ratio": round(rmse / real_rmse, 3) if real_rmse > 0 else None,
            "replay_angle_nrmsd_pct": _nrmsd_pct(twin_knee, real_knee),
            "replay_pw_nrmsd_pct": _nrmsd_pct((rep.pw_q_us - rep.pw_h_us)[log.on], (pw_q - pw_h)[log.on])}


def _nrmsd_pct(replayed: np.ndarray, real: np.ndarray) -> float | None:
    """Eq. 19 (%), None where the real signal is constant (no range to normalise by)."""
    return round(float(nrmsd(replayed, real)), 2) if np.ptp(real) > 0 else None


def compare(log: ema_control.ClosedLoopLog, rep: Replay, capacity: float, no_update: Replay | None = None,
            settled: tuple | None = None, ours: dict | None = None) -> dict:
    """The SPEC 8 row of one trial: the replay against what happened (module docstring); ``no_update``: the
    same replay on the identified leg without the forecast's capacity, beside it; ``settled``: the log's
    ``settled_settings`` when already known; ``ours``: our controllers on the twin (``twin_control.evaluate_trial``'s
    keys), null with a reason where not given."""
    real = ema_control.tracking(log)
    pw_q, pw_h = log.delivered_pw_us()
    on = log.on
    settings, offline = settled or settled_settings(log)
    metrics = replay_metrics(log, rep)
    row = {"trial": real["trial"], "controller": log.controller, "real_rmse_deg": round(real["rmse_deg"], 3),
           "replay_rmse_deg": metrics.pop("replay_rmse_deg"),
           "replay_angle_nrmsd_pct": metrics.pop("replay_angle_nrmsd_pct"),
           "replay_pw_nrmsd_pct": metrics.pop("replay_pw_nrmsd_pct"),
           **(ours or {"learned": {**{name: None for name in LEARNED}, "reason": "not run"}}), **metrics,
           "real_bias_deg": round(real["bias_deg"], 3), "on_s": real["on_s"], "samples": real["samples"],
           "loop_hz": real["loop_hz"], "pid_ts_s": 1.0 / settings.loop_hz, "co_activation": settings.co_activation,
           "capacity_factor": round(capacity, 4),
           "offline_max_abs_u_diff": float(f"{offline['max_abs_u_diff']:.3g}"),
           "offline_fraction_within_1e-6": round(offline["fraction_within_1e-6"], 4),
           "offline_max_abs_gain_diff": offline.get("max_abs_gain_diff"),
           "real_pw": {"quadriceps": _pw_stats(pw_q[on]), "hamstrings": _pw_stats(pw_h[on])},
           "replay_pw": {"quadriceps": _pw_stats(rep.pw_q_us[on]), "hamstrings": _pw_stats(rep.pw_h_us[on])},
           "settings": {k: log.settings[k] for k in ema_control.GUI_ROWS[2:]}, "notes": log.notes}
    if no_update is not None:
        row["no_update"] = replay_metrics(log, no_update)
    return row


def _in_band_fraction(ratios: list[float | None]) -> float:
    """Share of the trials whose ratio lies in RATIO_BAND (a trial without a ratio counts as outside)."""
    inside = [r is not None and RATIO_BAND[0] <= r <= RATIO_BAND[1] for r in ratios]
    return round(float(np.mean(inside)), 3)


def _median(values: list[float | None]) -> float | None:
    median = median_known(values)
    return None if median is None else round(median, 3)


def learned_summary(rows: list[dict]) -> dict:
    """Our controllers over the trials: per controller the median of its RMSE / the real RMSE (the trials it ran
    on), the best (lowest median) and issue 33's target for it, and the trials no controller can follow within
    420 us (the twin at 420 us held does not reach the reference's most extended angle)."""
    ratios = {name: [r["learned"][name] / r["real_rmse_deg"] for r in rows
                     if r["learned"].get(name) is not None and r["real_rmse_deg"] > 0] for name in LEARNED}
    per = {name: {"median_rmse_ratio": _median(v), "trials": len(v)} for name, v in ratios.items()}
    ranked = sorted((p["median_rmse_ratio"], name) for name, p in per.items() if p["median_rmse_ratio"] is not None)
    best = ranked[0][1] if ranked else None
    return {"controllers": per, "best": best, "ratio_target": LEARNED_RATIO_TARGET,
            "ratio_target_met": bool(ranked and ranked[0][0] <= LEARNED_RATIO_TARGET),
            "cannot_follow_within_420_us": [r["trial"] for r in rows if not r.get("follows_within_420_us", True)]}


def summary(rows: list[dict]) -> dict:
    """Medians over the replayed trials and issue 33's two twin targets; ``no_update``: the same figures of the
    replay on the identified leg without the forecast's capacity; ``learned``: our controllers
    (``learned_summary``)."""
    ratios = [r["rmse_ratio"] for r in rows]
    angle = _median([r["replay_angle_nrmsd_pct"] for r in rows])
    plain = [r["no_update"] for r in rows if "no_update" in r]
    no_update = {"rmse_ratio_in_band_fraction": _in_band_fraction([p["rmse_ratio"] for p in plain]),
                 "median_replay_angle_nrmsd_pct": _median([p["replay_angle_nrmsd_pct"] for p in plain])}
    return {"trials": len(rows), "median_real_rmse_deg": _median([r["real_rmse_deg"] for r in rows]),
            "median_replay_rmse_deg": _median([r["replay_rmse_deg"] for r in rows]),
            "median_rmse_ratio": _median(ratios), "rmse_ratio_in_band_fraction": _in_band_fraction(ratios),
            "median_replay_angle_nrmsd_pct": angle,
            "median_replay_pw_nrmsd_pct": _median([r["replay_pw_nrmsd_pct"] for r in rows]),
            "max_offline_u_diff": max(r["offline_max_abs_u_diff"] for r in rows),
            "no_update": no_update if plain else None, "learned": learned_summary(rows),
            "targets": {"rmse_ratio_band": list(RATIO_BAND),
                        "rmse_ratio_met": bool(_in_band_fraction(ratios) >= RATIO_SHARE),
                        "angle_nrmsd_target_pct": ANGLE_NRMSD_TARGET_PCT,
                        "angle_nrmsd_met": angle is not None and angle <= ANGLE_NRMSD_TARGET_PCT}}


def _fmt(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


OUR_COLOURS = {"MPC": "C1", "PPO-int": "C4", "SAC": "C8", "SAC-res": "C9"}


def _ours_panel(ax, log: ema_control.ClosedLoopLog, rows: np.ndarray, rep: Replay, row: dict, offset_deg: float,
                traces: dict) -> None:
    """The reference, the lab's controller on the twin and each of ours on it (its drawn run: ``traces``)."""
    t = log.imu_t_s[rows]
    ax.plot(t, PITCH_ZERO_DEG - log.reference_pitch_deg[rows] - offset_deg, "k--", lw=1, label="reference")
    ax.plot(t, rep.twin_knee_deg[rows] - offset_deg, "C3", lw=0.7, alpha=0.6, label="lab's controller on the twin")
    for name, (label, rmse_deg, t_s, knee_deg) in traces.items():
        ax.plot(t_s, knee_deg, OUR_COLOURS[name], lw=1, label=f"{label} (RMSE {rmse_deg:.1f} deg)")
    ax.set_ylabel("knee angle (deg)")
    ax.invert_yaxis()
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    follows = "" if row.get("follows_within_420_us", True) else (
        f": the twin cannot follow within 420 us (at 420 us held it reaches {row['reach_420_deg']:.0f} deg)")
    ax.set_title(f"our controllers on the twin, PW <= {PW_SAFETY_LIMIT_US:g} us (learned: the seed nearest the "
                 f"IQM){follows}", fontsize=9)


def figure(log: ema_control.ClosedLoopLog, rep: Replay, row: dict, offset_deg: float, plain: Replay | None = None,
           traces: dict | None = None):
    """Reference, real and replayed knee angle (sensor zero taken off; ``plain``: the no-update replay too); our
    controllers on the twin beneath it (``traces``: ``twin_control.evaluate_trial``'s, where given); PW at the
    bottom (hamstrings negative)."""
    ratios = [3, 3, 2] if traces else [3, 2]
    fig, axes = plt.subplots(len(ratios), 1, figsize=(11, 2.75 * len(ratios)), sharex=True,
                             gridspec_kw={"height_ratios": ratios})
    top, bottom = axes[0], axes[-1]
    start, end = log.on_span_s
    rows = log.valid & (log.imu_t_s >= start - SETTLE_S) & (log.imu_t_s <= end)
    if traces:
        _ours_panel(axes[1], log, rows, rep, row, offset_deg, traces)
    t = log.imu_t_s[rows]
    top.plot(t, PITCH_ZERO_DEG - log.reference_pitch_deg[rows] - offset_deg, "k--", lw=1, label="reference")
    top.plot(t, PITCH_ZERO_DEG - log.pitch_deg[rows] - offset_deg, "C0", lw=1,
             label=f"real leg (RMSE {row['real_rmse_deg']:.1f} deg)")
    nrmsd_text = _fmt(row["replay_angle_nrmsd_pct"], ".0f")
    top.plot(t, rep.twin_knee_deg[rows] - offset_deg, "C3", lw=1,
             label=f"twin replay (RMSE {row['replay_rmse_deg']:.1f} deg, NRMSD {nrmsd_text} %)")
    if plain is not None:
        top.plot(t, plain.twin_knee_deg[rows] - offset_deg, "C2", lw=0.7, alpha=0.7,
                 label=f"replay, no forecast (RMSE {row['no_update']['replay_rmse_deg']:.1f} deg)")
    top.set_ylabel("knee angle (deg)")
    top.invert_yaxis()  # extension (smaller knee angle) upwards, as the lab's pitch
    top.legend(loc="upper right", fontsize=8)
    top.set_title(f"{row['trial']} ({row['controller']}): the lab's controller on the real leg and on the twin")
    passes = (log.loop_t_s >= start - SETTLE_S) & (log.loop_t_s <= end)
    pw_q, pw_h = log.delivered_pw_us()
    bottom.plot(log.loop_t_s[passes], (pw_q - pw_h)[passes], "C0", lw=0.8, label="real (delivered)")
    bottom.plot(log.loop_t_s[passes], (rep.pw_q_us - rep.pw_h_us)[passes], "C3", lw=0.8,
                label=f"twin replay (NRMSD {_fmt(row['replay_pw_nrmsd_pct'], '.0f')} %)")
    for limit in (PW_SAFETY_LIMIT_US, -PW_SAFETY_LIMIT_US):
        bottom.axhline(limit, color="grey", ls=":", lw=0.8)
    bottom.set_ylabel("PW (us): + quadriceps, - hamstrings")
    bottom.set_xlabel("log time (s)")
    bottom.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def readme(doc: dict) -> str:
    s = doc["summary"]
    lines = ["# Closed-loop twins: the lab's controllers replayed on the identified leg", "",
             f"Command: `{doc['command']}` ({doc['elapsed_s']:.0f} s). Twin: the leg identified on "
             f"{', '.join(doc['identified_on'])} (NRMSD {doc['identification_nrmsd_pct']:.2f} %), sensor zero "
             f"{doc['sensor_offset_deg']:.3f} deg, delays {doc['delays_s']}. The lab's PW (up to 500 us) is replayed "
             "as recorded; no controller of this project may exceed 420 us.", "",
             "| trial | controller | loop Hz | real RMSE (deg) | replay RMSE (deg) | ratio | angle NRMSD (%) | "
             "PW NRMSD (%) | real bias (deg) | replay bias (deg) | capacity | no-update ratio | "
             "no-update angle NRMSD (%) | offline max abs(u diff) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in doc["trials"]:
        plain = r.get("no_update", {})
        lines.append(f"| {r['trial']} | {r['controller']} | {r['loop_hz']:g} | {r['real_rmse_deg']:.2f} | "
                     f"{r['replay_rmse_deg']:.2f} | {_fmt(r['rmse_ratio'], '.2f')} | "
                     f"{_fmt(r['replay_angle_nrmsd_pct'], '.1f')} | {_fmt(r['replay_pw_nrmsd_pct'], '.1f')} | "
                     f"{r['real_bias_deg']:.2f} | {r['replay_bias_deg']:.2f} | {r['capacity_factor']:.2f} | "
                     f"{_fmt(plain.get('rmse_ratio'), '.2f')} | {_fmt(plain.get('replay_angle_nrmsd_pct'), '.1f')} | "
                     f"{r['offline_max_abs_u_diff']:.2g} |")
    band = s["targets"]["rmse_ratio_band"]
    share_pct = s["rmse_ratio_in_band_fraction"] * 100
    ratio_met = "met" if s["targets"]["rmse_ratio_met"] else "not met"
    lines += ["", f"Replay RMSE / real RMSE within {band[0]}-{band[1]} on {share_pct:.0f} % of the trials "
              f"(target >= 75 %: {ratio_met}); median "
              f"replayed-angle NRMSD {_fmt(s['median_replay_angle_nrmsd_pct'], '.1f')} % (target <= 20 %: "
              f"{'met' if s['targets']['angle_nrmsd_met'] else 'not met'}).", "",
              "Errors are the lab's (reference - pitch), equal to this project's measured - reference knee angle: a "
              "positive bias is a knee short of the reference. Capacity: the quadriceps capacity factor the session's "
              "forecast gives the trial (the twin); no-update: the same replay on the identified leg as it is "
              "(capacity 1). Offline: the logged error sequence run through the replayed controller reproduces the "
              "logged u to within the last column (Ts = 1 / loop rate; the lab's derivative on u two passes back, as "
              "its code calls it).", "", *learned_readme(doc)]
    if doc["skipped"]:
        lines += ["Not replayed: " + "; ".join(f"{x['trial']} ({x['reason']})" for x in doc["skipped"]), ""]
    return "\n".join(lines)


def learned_readme(doc: dict) -> list[str]:
    """The README's section on our controllers on the twins (``twin_control``)."""
    s, sensor = doc["summary"]["learned"], doc["sensor"]
    lines = ["## Our controllers on the twins", "",
             f"Each trial's recorded reference as KneeFES-v0's `recorded` task on its twin at PW <= "
             f"{PW_SAFETY_LIMIT_US:g} us, quadriceps only, {1 / twin_control.CONTROL_DT_S:g} Hz, through the "
             f"identified sensor (zero {sensor['offset_deg']:.3f} deg, AR(1) noise {sensor['noise_rms_deg']:.3f} deg "
             f"RMS, lag-1 correlation {sensor['noise_lag1_correlation']:.3f} at {sensor['noise_dt_s']:g} s) and the "
             f"quadriceps' delay; models from `{doc['models_dir']}`. "
             "RMSE (deg) over the on span against the recorded reference, as `real RMSE`; learned controllers: IQM "
             "over training seeds [min, max]. Reach: the twin's most extended knee angle at 420 us held, against the "
             "reference's; sat.: the median seed's share of the on span at 420 us.", "",
             "| trial | real RMSE | " + " | ".join(LEARNED) + " | reach at 420 us / reference (deg) | "
             + " | ".join(f"{name} sat." for name in LEARNED) + " |",
             "|---|---|" + "---|" * (2 * len(LEARNED) + 1)]
    for r in doc["trials"]:
        learned, interval = r["learned"], r.get("learned_interval", {})
        cells = [_fmt(learned[name], ".2f") + (f" [{interval[name][0]:.2f}, {interval[name][1]:.2f}]"
                                                if name in interval else "") for name in LEARNED]
        sat = [_fmt(r.get("learned_pw", {}).get(name, {}).get("saturated_fraction"), ".2f") for name in LEARNED]
        reach = (f"{r['reach_420_deg']:.1f} / {r['reference_most_extended_deg']:.1f}"
                 + ("" if r["follows_within_420_us"] else " (cannot follow)")) if "reach_420_deg" in r else "n/a"
        lines.append(f"| {r['trial']} | {r['real_rmse_deg']:.2f} | " + " | ".join(cells) + f" | {reach} | "
                     + " | ".join(sat) + " |")
    ratios = ", ".join(f"{name} {_fmt(p['median_rmse_ratio'], '.2f')} ({p['trials']} trials)"
                       for name, p in s["controllers"].items())
    met = "met" if s["ratio_target_met"] else "not met"
    lines += ["", f"Median over trials of our RMSE / the real RMSE: {ratios}; best {s['best'] or 'none'} (target <= "
              f"{s['ratio_target']:g}: {met}).", ""]
    if s["cannot_follow_within_420_us"]:
        lines += ["Cannot be followed within 420 us (the twin at 420 us held stays short of the reference's most "
                  "extended angle): " + ", ".join(s["cannot_follow_within_420_us"]) + ".", ""]
    reasons = {r["learned"]["reason"] for r in doc["trials"] if r["learned"].get("reason")}
    if reasons:
        lines += ["Not evaluated: " + " / ".join(sorted(reasons)), ""]
    return lines


def _progress(text: str) -> None:
    print(f"[twin {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def recorded_trial(log: ema_control.ClosedLoopLog) -> twin_control.RecordedTrial:
    """What our controllers track of a trial (``twin_control.RecordedTrial``): the lab's reference as a knee angle."""
    rows = log.valid
    return twin_control.RecordedTrial(log.on_span_s, log.imu_t_s[rows], PITCH_ZERO_DEG - log.reference_pitch_deg[rows],
                                      log.tracked()[rows])


def run_twins(folder: Path, template: str, frequency_hz: float, progress=_progress, models_dir: Path = MODELS_DIR,
              plan_residual: bool = True) -> tuple[dict, list]:
    """Every closed-loop trial of the session replayed on its twin, and our controllers (``models_dir``;
    ``plan_residual``: SAC-res too) on it: (the twin.json document without the command, [(log, replay, row,
    no-update replay, our controllers' traces)] for the figures)."""
    t_start = time.perf_counter()
    recs = load_session(folder, frequency_hz)
    closed = [r for r in recs if r.metadata["controller"] in ema_control.MODE_OF_KIND]
    if not closed:
        raise UsageError(f"{folder}: no closed-loop trial (pid, pid-ilc, pid-es) in this session")
    ident, state = session_twins(recs, template, progress)
    identified_on = {Path(name).stem for name in ident.recordings}
    sensor = twin_control.identified_sensor(ident, [r for r in recs if Path(r.path).stem in identified_on])
    found, why = twin_control.controllers(models_dir, sensor, plan_residual)
    done, skipped = [], []
    for rec in closed:
        stem = Path(rec.path).stem
        if stem not in state:
            skipped.append({"trial": stem, "reason": skip_reason(rec) or "not a later trial"})
            continue
        try:
            log = ema_control.load(rec.path)
            ema_control.tracking(log)
        except ema.EmaFormatError as exc:
            skipped.append({"trial": stem, "reason": str(exc)})
            continue
        settled = settled_settings(log)
        capacity, delay_s = state[stem]
        leg = twin_leg(ident, capacity, log, delay_s)
        rep = replay(leg, log, settled[0])
        plain = replay(twin_leg(ident, 1.0, log), log, settled[0])
        with single_threaded():  # MPC's re-plans and SAC-res's plans: threads only contend
            ours, traces = twin_control.evaluate_trial(recorded_trial(log), leg, sensor, found, why)
        row = {**compare(log, rep, capacity, plain, settled, ours), "quadriceps_delay_ms": round(1e3 * delay_s, 1)}
        learned = ", ".join(f"{name} {_fmt(value, '.1f')}" for name, value in row["learned"].items() if name in LEARNED)
        progress(f"{stem}: real RMSE {row['real_rmse_deg']:.1f} deg, replay {row['replay_rmse_deg']:.1f} deg, "
                 f"angle NRMSD {row['replay_angle_nrmsd_pct']:.1f} %; ours: {learned} deg")
        done.append((log, rep, row, plain, traces))
    if not done:
        raise UsageError("no closed-loop trial can be replayed: " + "; ".join(f"{s['trial']}: {s['reason']}"
                                                                              for s in skipped))
    rows = [row for _, _, row, _, _ in done]
    doc = {"identified_on": [Path(r).stem for r in ident.recordings], "identification_nrmsd_pct": ident.nrmsd_pct,
           "sensor_offset_deg": ident.sensor_offset_deg, "delays_s": ident.leg.delays_s,
           "sensor": asdict(sensor), "models_dir": str(models_dir),
           "frequency_hz": frequency_hz, "trials": rows, "skipped": skipped, "summary": summary(rows),
           "elapsed_s": time.perf_counter() - t_start}
    return doc, done


def main(argv=None) -> int:
    parser = session_parser("python -m fes_gym.realdata.twin", "Replay the lab's closed-loop controllers on the "
                            "session's identified leg (its twin) and compare with what happened (EMA .mat logs).")
    parser.add_argument("--models", type=Path, help="trained controllers to run on the twins (default: the "
                                                    "checkout's results/models)")
    parser.add_argument("--plan-residual", action=argparse.BooleanOptionalAction, default=True,
                        help="run SAC-res too, its feedforward planned on each trial's reference (seconds a trial, "
                             "kept in the plan cache; default: yes)")
    args = parser.parse_args(argv)
    if args.models is not None:
        input_folder(args.models, "--models")
    refuse_output_in_input(args)
    command = " ".join(["python -m fes_gym.realdata.twin", *(sys.argv[1:] if argv is None else argv)])
    with Outputs() as outputs:
        outputs.folder(args.out, "--out")
        doc, done = run_twins(args.folder, args.template, args.frequency_hz, models_dir=args.models or MODELS_DIR,
                              plan_residual=args.plan_residual)
        doc = {"command": command, **doc}
        for log, rep, row, plain, traces in done:
            write_output(outputs, args.out / f"{row['trial']}.png",
                         figure=figure(log, rep, row, doc["sensor_offset_deg"], plain, traces))
        write_output(outputs, args.out / "twin.json", json_text(doc))
        write_output(outputs, args.out / "README.md", readme(doc))
    _progress(f"wrote {args.out}/twin.json, README.md and {len(done)} figures ({doc['elapsed_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(run(main, prog="python -m fes_gym.realdata.twin"))
