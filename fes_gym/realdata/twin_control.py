"""Our controllers on a closed-loop trial's twin (``fes_gym.realdata.twin``): MPC, PPO-int, SAC and SAC-res, each
tracking the reference the lab's controller tracked, as the lab's sensor reads the twin, within 420 us.

The task is KneeFES-v0's ``recorded`` task on the trial's twin (``twin.twin_leg``, its PW limit this project's
420 us, not the lab's 500), quadriceps only (the reduced system the models were trained on), at the env's control
rate (20 Hz, the models' own), over the controller's on span from the leg at rest. Its reference is the lab's at the
log's valid IMU rows as a knee angle, the sensor zero taken off, linear between rows. Between controller and twin
(``fes_gym.envs.real_setup``): the quadriceps' identified delay (rounded to control intervals) and the sensor: the
identified zero and the rest noise (identify.json's ``fit.rest_noise``: an AR(1) noise of its RMS and lag-1
correlation at the interval the rests were read at).

MPC plans with the twin's leg (what the identification and the session's forecast know, not its delay) and takes
the sensor zero off the reading. A learned controller is every training seed found in the models folder
(``agents.models``), each run once on the same noise draw. SAC-res needs its feedforward planned on each trial's
reference (a synthesis of the whole on span: tens of seconds a trial), so it runs only when asked
(``plan_residual``); the plans are kept in ``agents.plans``' disk cache.

A controller's value on a trial is its tracking RMSE (deg) over the on span at the log's valid IMU rows, against the
recorded reference, with the twin's angle as the sensor reads it without its noise (linear between control
instants): the measure of ``replay_rmse_deg``, beside ``real_rmse_deg``. Over training seeds: the IQM (a 25 %
trimmed mean, rliable's ``aggregate_iqm``), with each seed's value and their [min, max].
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.stats import trim_mean

from agents.base import Policy, rollout
from agents.models import REPETITIVE_MODELS, model_files
from fes_gym.envs.knee_fes import RECORDED, KneeFESEnv
from fes_gym.envs.real_setup import DelayedCommand, SensorReading
from fes_gym.envs.references import most_extended_deg
from fes_gym.errors import InputError, SolveFailed
from fes_gym.model import PW_SAFETY_LIMIT_US, LegParams
from fes_gym.noise import reading_interval_s

CONTROLLERS = ("MPC", "PPO-int", "SAC", "SAC-res")
LEARNED_MODELS = {name: REPETITIVE_MODELS[name] for name in CONTROLLERS[1:]}
CONTROL_DT_S = 0.05  # the env's default, the rate every model was trained at
NOISE_SEED = 0  # one noise draw, the same for every controller and training seed (paired)
SATURATED_US = PW_SAFETY_LIMIT_US - 0.5  # a control interval at this PW or more is at the limit
REACH_MARGIN_DEG = 1.0  # a reference the twin's most extended angle at 420 us misses by more cannot be followed
RESIDUAL_NOT_PLANNED = ("its feedforward, planned on each trial's recorded reference, was left out "
                        "(--no-plan-residual)")


@dataclass(frozen=True)
class Sensor:
    """The lab's angle sensor as identified: its zero (it reads the knee angle plus ``offset_deg``) and its rest
    noise (RMS, and the correlation of two samples ``noise_dt_s`` apart, at least 0)."""

    offset_deg: float
    noise_rms_deg: float = 0.0
    noise_lag1_correlation: float = 0.0
    noise_dt_s: float = 0.01


def identified_sensor(ident, recordings) -> Sensor:
    """The sensor of an identification (``IdentifyResult``) on ``recordings``: no noise where it found no rest."""
    rest = ident.extra.get("noise", {}).get("rest_noise")
    if rest is None:
        return Sensor(ident.sensor_offset_deg)
    return Sensor(ident.sensor_offset_deg, rest["rms_deg"], max(rest["lag1_correlation"], 0.0),
                  reading_interval_s(recordings))


@dataclass(frozen=True)
class RecordedTrial:
    """What our controllers need of a closed-loop trial: the controller's on span (log time, s), and at the log's
    valid IMU rows their times ``t_s`` and the reference the lab's controller had there as a knee angle in the
    sensor's frame (``reference_deg``: 90 - reference pitch); ``tracked``: the rows that count for tracking."""

    on_span_s: tuple[float, float]
    t_s: np.ndarray
    reference_deg: np.ndarray
    tracked: np.ndarray

    def control_grid(self, offset_deg: float, dt_s: float = CONTROL_DT_S) -> tuple[np.ndarray, np.ndarray]:
        """(log time of each control instant over the on span, the knee reference there with the sensor zero
        taken off): the ``recorded`` task's reference."""
        start, end = self.on_span_s
        n = max(1, math.ceil((end - start) / dt_s - 1e-9))
        t_s = start + np.arange(n + 1) * dt_s
        return t_s, np.interp(t_s, self.t_s, self.reference_deg) - offset_deg

    def rmse_deg(self, t_s: np.ndarray, knee_deg: np.ndarray, offset_deg: float) -> float:
        """Tracking RMSE (deg) at the tracked rows of a knee angle given at log times ``t_s``, as the sensor reads it
        (the lab's error: reference - pitch = measured - reference knee angle)."""
        reading = np.interp(self.t_s[self.tracked], t_s, knee_deg) + offset_deg
        return float(np.sqrt(np.mean((reading - self.reference_deg[self.tracked]) ** 2)))


def controller_leg(twin_leg: LegParams) -> LegParams:
    """The twin as our controllers get it: PW limit 420 us, no delays (``DelayedCommand`` applies them)."""
    return replace(twin_leg, pw_max_us=PW_SAFETY_LIMIT_US, quadriceps=replace(twin_leg.quadriceps, delay_s=0.0),
                   hamstrings=replace(twin_leg.hamstrings, delay_s=0.0))


def twin_env(leg: LegParams, reference_deg: np.ndarray, sensor: Sensor, delay_s: float):
    """The ``recorded`` task on ``leg`` (``controller_leg``), the quadriceps' command ``delay_s`` late, observed
    through ``sensor``."""
    env = KneeFESEnv(subject=leg, fcm=leg.quadriceps.fcm_n, task=RECORDED, reference_deg=reference_deg,
                     muscles="quadriceps", control_dt=CONTROL_DT_S)
    return SensorReading(DelayedCommand(env, [delay_s]), sensor.offset_deg, sensor.noise_rms_deg,
                         sensor.noise_lag1_correlation, sensor.noise_dt_s)


def controllers(models_dir: Path, sensor: Sensor, plan_residual: bool) -> tuple[dict, dict[str, str]]:
    """(name -> [(training seed or None, policy)] of each controller that can run, name -> why for the others)."""
    from agents.mpc import synthesis_mpc
    from agents.sb3 import SB3Policy

    found, why = {}, {}
    try:
        found["MPC"] = [(None, synthesis_mpc(sensor.offset_deg))]
    except ImportError as exc:
        why["MPC"] = f"no MPC controller (fes_gym.synthesis.mpc: {exc})"
    for name, stem in LEARNED_MODELS.items():
        files = model_files(models_dir, stem)
        if not files:
            why[name] = f"no trained model {stem}_seed*.zip in {models_dir}"
        elif name == "SAC-res" and not plan_residual:
            why[name] = RESIDUAL_NOT_PLANNED
        else:
            try:
                found[name] = [(seed, SB3Policy(path)) for seed, path in files]
            except ValueError as exc:
                why[name] = str(exc)
    return found, why


@dataclass
class Run:
    """One controller (one training seed) on a twin: its RMSE (deg), the share of the control intervals at the PW
    limit, the largest PW delivered (us) and the knee angle (deg) at the control instants."""

    rmse_deg: float
    saturated_fraction: float
    max_pw_us: float
    knee_deg: np.ndarray


def run_once(env, policy: Policy, trial: RecordedTrial, t_s: np.ndarray, offset_deg: float) -> Run:
    """``policy`` over the trial's on span on ``env`` (``twin_env``); a SolveFailed (SAC-res's plan) is raised."""
    metrics, tr = rollout(env, policy, seed=NOISE_SEED)
    if metrics["terminated"]:
        raise SolveFailed(f"the knee left the safe range at {tr['t_s'][-1]:.2f} s")
    pw_us = tr["pw_q_us"][1:]  # the PW delivered in each control interval
    return Run(trial.rmse_deg(t_s, tr["theta_deg"], offset_deg), float(np.mean(pw_us >= SATURATED_US)),
               float(pw_us.max()), tr["theta_deg"])


def iqm(values) -> float:
    """Interquartile mean: the 25 % trimmed mean (rliable's ``aggregate_iqm``)."""
    return float(trim_mean(np.asarray(values, dtype=np.float64), 0.25))


def evaluate_trial(trial: RecordedTrial, twin_leg: LegParams, sensor: Sensor, found: dict,
                   why: dict[str, str]) -> tuple[dict, dict]:
    """Every controller of ``found`` on one trial's twin: (the twin.json keys of its row, name -> (label, RMSE, log
    times, knee angle) of the run drawn: MPC's, a learned controller's seed nearest its IQM)."""
    leg = controller_leg(twin_leg)
    t_s, reference_deg = trial.control_grid(sensor.offset_deg)
    reach_deg = most_extended_deg(leg, CONTROL_DT_S)
    out = {"learned": {name: None for name in CONTROLLERS}, "learned_seeds": {}, "learned_interval": {},
           "learned_pw": {}, "learned_wall_s": {}, "reach_420_deg": round(reach_deg, 2),
           "reference_most_extended_deg": round(float(reference_deg.min()), 2),
           "follows_within_420_us": bool(reach_deg <= reference_deg.min() + REACH_MARGIN_DEG)}
    reasons, traces = dict(why), {}
    try:
        env = twin_env(leg, reference_deg, sensor, twin_leg.quadriceps.delay_s)
    except InputError as exc:  # a reference outside the safe range
        return {**out, "learned": {**out["learned"], "reason": str(exc)}}, traces
    for name, agents in found.items():
        start = time.perf_counter()
        try:
            runs = {seed: run_once(env, policy, trial, t_s, sensor.offset_deg) for seed, policy in agents}
        except SolveFailed as exc:
            reasons[name] = str(exc)
            continue
        rmse = [r.rmse_deg for r in runs.values()]
        out["learned"][name] = round(iqm(rmse), 3)
        out["learned_wall_s"][name] = round(time.perf_counter() - start, 2)
        out["learned_pw"][name] = {"max_us": round(max(r.max_pw_us for r in runs.values()), 1),
                                   "saturated_fraction": round(float(np.median([r.saturated_fraction
                                                                                for r in runs.values()])), 3)}
        drawn = min(runs, key=lambda s: abs(runs[s].rmse_deg - out["learned"][name]))
        if drawn is not None:
            out["learned_seeds"][name] = {str(seed): round(r.rmse_deg, 3) for seed, r in runs.items()}
            out["learned_interval"][name] = [round(min(rmse), 3), round(max(rmse), 3)]
        traces[name] = (name if drawn is None else f"{name} seed {drawn}", runs[drawn].rmse_deg, t_s,
                        runs[drawn].knee_deg)
    if reasons:
        out["learned"]["reason"] = "; ".join(f"{name}: {text}" for name, text in reasons.items())
    return out, traces
