"""A real knee-FES session end to end: convert, identify on the recruitment curves, then forecast and diagnose.

Command line::

    python -m fes_gym.realdata FOLDER --out results/realdata/ [--template S6L] [--frequency-hz 50]

FOLDER holds one session's EMA logs (``fes_gym.datasets.ema``), named so that they sort in time order
(``DATE_HHMMSS_KIND.mat``). The recruitment-curve trials that open the session identify the leg
(``fes_gym.identify``); every later trial is then, in time order:

1. **forecast** by the model in force: the identified leg with the quadriceps capacity the earlier trials
   taught, carried forward by the session-level physics their capacities show: a capacity that falls with
   the quadriceps charge delivered so far in the session and does not recover in the breaks, and that
   moves with the stimulation current (``trend_capacity``: a robust log-linear fit, from the second taught
   trial on; before, the last one), and with the quadriceps' electromechanical delay the earlier trials showed (a
   constant of the leg: the median of their own refits; before any, the identified one). Each teaching trial
   refits the two together (``refit_state``): on the shared session the recruitment curves' slow ramps traded the
   delay with the contraction rate (183 ms identified), where its later trials' bursts fit best with the model
   50-150 ms earlier on 8 of 10;
2. **diagnosed** against that model (``fes_gym.diagnose``), which names what changed; the model in force
   takes on the capacity part in its own form (the trial's quadriceps capacity and delay refitted on the
   trial, the figures the next forecast starts from): the diagnosis' ``force_capacity_shift`` also moves Kcm
   and a sensor lag, and its other effects (recruitment, stiffness ...) are reported, not carried, since
   carrying them did not forecast better on the one session at hand;
3. compared with, on the same samples: a leg that never moves (the angle before the first pulse, the
   model-free floor), the identified leg with no update, the seed's remedy (the quadriceps Fcm refitted on
   the previous trial), the Hammerstein model identified on the same recruitment curves as it is, and the
   same Hammerstein model updated by the forecast's own rule (its quadriceps gain refitted on each trial
   that teaches the forecast a capacity, carried by the same trend): the fair baseline; and Ding's muscle model
   (``fes_gym.model.muscles.ding``) identified on the same trials and updated by the same rule (its quadriceps
   A_scale as the capacity), so that which muscle model forecasts this leg best is measured, not assumed.

Once every trial is walked, the session is fitted as one account (``fes_gym.realdata.joint``): the stimulated
trials together, the identified leg at the session's delay, the quadriceps' capacity and recruitment curve as
courses in the charge delivered, the form chosen on the last trials; the states it names join ``session_effects``
(``"source": "joint_account"``), beside the effects the trials' own diagnoses share.

A later trial that delivers no pulse, or that the diagnosis refuses (``diagnose.core.refusal``: too short,
sampled too slowly), is listed in ``skipped`` with the reason and left out of every median and target; the
charge it delivered still counts. A trial whose current changes within it is simulated pulse by pulse at
its current (``simulator.at_currents``); it enters the trend at its charge-weighted mean current.

A trial teaches a capacity only where its largest quadriceps pulse recruits at least ``MIN_RECRUITMENT``
on the identified curve: below, a capacity factor only stands in for a threshold the curve has wrong
(with an earlier identification of this session, a trial at 200-345 us taught x4.1 and the next forecast
went from 21 % to 43 %).

NRMSD is Eq. 19 over the measured range (``fes_gym.criteria.nrmsd``), on the samples outside the angle
gaps the reader reported. Writes ``session.json``, ``identify.json``, ``README.md`` and figures into OUT.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares, minimize_scalar

from fes_gym import hammerstein
from fes_gym.cli.common import ArgumentParser, Outputs, UsageError
from fes_gym.criteria import nrmsd
from fes_gym.datasets import ema
from fes_gym.diagnose import diagnose
from fes_gym.diagnose.core import refusal
from fes_gym.identify import identify, leg_with, model_angle, recording_current_ma
from fes_gym.io import recording_currents
from fes_gym.model.muscles import muscle_model_of
from fes_gym.realdata.joint import JointTrial, joint_account
from fes_gym.realdata.report import write_report
from fes_gym.realdata.spread import trial_spread
from fes_gym.simulator import at_currents
from fes_gym.subjects import load_subject

CAPACITY_BOUNDS = (0.1, 5.0)  # a one-parameter capacity refit searches this factor range
TREND_MIN_TRIALS = 2  # a charge trend is fitted from this many taught capacities on (before: the last one)
CHARGE_SCALE_MC = 100.0  # charges enter the trend fit in units of 100 mC (the fit's parameters of order 1)
TREND_F_SCALE = 0.3  # soft-L1 scale of the trend fit in ln(capacity): a trial 35 % off its trend counts less
TREND_REACH = 2.0  # a trend from a few trials is not extrapolated beyond 2x the capacities they taught
# a trial whose largest quadriceps pulse recruits less than this (Eq. 3, the identified curve at its current)
# teaches no capacity: there the capacity trades off with the recruitment threshold, not with the force
MIN_RECRUITMENT = 0.1
DELAY_Q = "quadriceps.delay_s"
DELAY_BOUNDS_S = (0.0, 0.25)  # what a trial's refit may give the quadriceps delay: identify's range
DELAY_GRID_POINTS = 11  # the refit's first delay grid: every 25 ms of DELAY_BOUNDS_S
DELAY_STEP_S = 0.005  # and its second, about the best of the first
REST_S = 0.5  # the never-moving leg holds the median angle of the samples before the first pulse (at most this long)
MODELS = ("forecast", "never_moving", "no_update", "seed_remedy", "hammerstein", "hammerstein_updated", "ding_updated")
UPDATED = ("forecast", "hammerstein_updated", "ding_updated")  # the models the same update rule carries


@dataclass
class Model:
    """The identified leg and how it predicts a recording: ``identify``'s values, with a capacity factor on the
    quadriceps' force scale (its muscle model's ``force_key``: Fcm for Huxley, A_scale for Ding)."""

    ident: object  # fes_gym.identify.IdentifyResult

    def values(self, capacity: float = 1.0, delay_s: float | None = None) -> dict[str, float]:
        values = dict(self.ident.values)
        values[f"quadriceps.{muscle_model_of(self.ident.leg).force_key}"] *= capacity
        if delay_s is not None:
            values[DELAY_Q] = delay_s
        return values

    @property
    def identified_delay_s(self) -> float:
        return self.ident.values[DELAY_Q]

    def angle(self, rec: ema.EmaRecording, capacity: float = 1.0, delay_s: float | None = None) -> np.ndarray:
        """The knee angle (deg) the model predicts for the recording, as its sensor reads it, with a capacity
        factor and the quadriceps delay ``delay_s`` (None: the identified one)."""
        return model_angle(self.ident.leg, self.values(capacity, delay_s), rec, self.ident.reference_current_ma)

    def peak_recruitment(self, rec: ema.EmaRecording) -> float:
        """The share of the quadriceps brought into play by the recording's largest PW (Eq. 3 for Huxley), on the
        identified curve at the recording's current."""
        leg, pw_q, _, _ = self.for_diagnosis(rec, 1.0)
        return muscle_model_of(leg).activation(leg, "quadriceps", float(pw_q.max()))

    def for_diagnosis(self, rec: ema.EmaRecording, capacity: float, delay_s: float | None = None):
        """What ``diagnose`` takes so that its nominal model is this one (``model_angle``): the leg (its delays
        and sensor zero included: ``diagnose`` takes them off) at the recording's currents, and the PW that
        stands for them (``simulator.at_currents``). The PW is a recording's (up to 1000 us, SPEC §1):
        ``diagnose(..., recorded_pw=True)`` takes it as recorded."""
        leg = leg_with(self.ident.leg, self.values(capacity, delay_s), self.ident.reference_current_ma)
        leg, pw_q, pw_h = at_currents(leg, rec.pw_q_us, rec.pw_h_us, recording_current_ma(rec))
        return leg, pw_q, pw_h, rec.knee_angle_deg


@dataclass
class UpdatedHammerstein:
    """The Hammerstein model with a capacity factor on its quadriceps gain: what the forecast's rule updates."""

    ham: object  # fes_gym.hammerstein.HammersteinResult

    @property
    def identified_delay_s(self) -> float:
        return self.ham.params[DELAY_Q]

    def angle(self, rec: ema.EmaRecording, capacity: float = 1.0, delay_s: float | None = None) -> np.ndarray:
        return self.ham.predict(rec, capacity, delay_s)


@dataclass
class TrialResult:
    """One walked trial: the NRMSD of each model (``MODELS``) and what its diagnosis found."""

    trial: str
    controller: str
    charge_before_mc: float
    nrmsd_pct: dict[str, float | None]
    forecast_capacity: float
    in_sample_capacity: float
    teaches_capacity: bool
    peak_recruitment: float
    in_sample_nrmsd_pct: float
    effects: list[dict]
    heldout_nominal_nrmsd_pct: float
    heldout_corrected_nrmsd_pct: float
    unexplained: bool
    explanation: str
    angle_gaps: int
    quadriceps_current_ma: float | None = None
    current_changes: bool = False
    hammerstein_forecast_gain: float = 1.0
    hammerstein_in_sample_gain: float = 1.0
    ding_forecast_capacity: float | None = None  # Ding's quadriceps A_scale factor, forecast and refitted
    ding_in_sample_capacity: float | None = None
    # per updated model (``UPDATED``): the quadriceps delay (s) it forecast and the one the trial's refit gave
    delays_s: dict[str, dict[str, float | None]] = field(default_factory=dict)
    noise_floor_deg: float | None = None  # the diagnosis' measured noise floor (RMS) on this trial
    traces: dict[str, np.ndarray] = field(default_factory=dict, repr=False)  # MODELS' angles (gaps NaN), t_s, PW

    def to_json(self) -> dict:
        out = {"trial": self.trial, "controller": self.controller}
        out.update({f"{m}_nrmsd_pct": _round(self.nrmsd_pct[m]) for m in MODELS})
        out.update(effects=self.effects, heldout_nominal_nrmsd_pct=_round(self.heldout_nominal_nrmsd_pct),
                   heldout_corrected_nrmsd_pct=_round(self.heldout_corrected_nrmsd_pct), unexplained=self.unexplained,
                   explanation=self.explanation, charge_before_mc=round(self.charge_before_mc, 2),
                   forecast_capacity_factor=round(self.forecast_capacity, 4),
                   in_sample_capacity_factor=round(self.in_sample_capacity, 4),
                   teaches_capacity=self.teaches_capacity, peak_quadriceps_recruitment=round(self.peak_recruitment, 4),
                   in_sample_capacity_nrmsd_pct=_round(self.in_sample_nrmsd_pct), angle_gaps=self.angle_gaps,
                   quadriceps_current_ma=None if self.quadriceps_current_ma is None
                   else round(self.quadriceps_current_ma, 3), current_changes_within_trial=self.current_changes,
                   hammerstein_forecast_gain_factor=round(self.hammerstein_forecast_gain, 4),
                   hammerstein_in_sample_gain_factor=round(self.hammerstein_in_sample_gain, 4),
                   ding_forecast_capacity_factor=_round(self.ding_forecast_capacity, 4),
                   ding_in_sample_capacity_factor=_round(self.ding_in_sample_capacity, 4),
                   quadriceps_delay_ms={m: {k: None if v is None else round(1e3 * v, 1) for k, v in d.items()}
                                        for m, d in self.delays_s.items()})
        return out


def _round(x: float | None, digits: int = 2) -> float | None:
    return None if x is None else round(float(x), digits)


def load_session(folder: Path, frequency_hz: float) -> list[ema.EmaRecording]:
    """Every .mat log of the folder, in time order (their names sort so); a log that is byte for byte an earlier one
    (a copy under another name) is refused, as the session would count its trial twice."""
    if not folder.exists():
        raise UsageError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise UsageError(f"{folder}: not a folder")
    paths = sorted(folder.glob("*.mat"))
    if not paths:
        raise UsageError(f"{folder}: no .mat logs in this folder")
    recs = [ema.load(p, frequency_hz) for p in paths]  # each read (or refused) before its bytes are compared
    seen: dict[str, Path] = {}
    for p in paths:
        with open(p, "rb") as f:  # streamed: a 10-hour log is hundreds of MB
            digest = hashlib.file_digest(f, "sha256").hexdigest()
        if digest in seen:
            raise UsageError(f"{p}: the same log as {seen[digest].name} (a copy?): a session holds each trial once")
        seen[digest] = p
    return recs


def _quadriceps_current_per_sample(rec: ema.EmaRecording) -> np.ndarray:
    """The quadriceps current (mA) at each sample: the recording's one current, or its own per sample."""
    current = recording_current_ma(rec)["quadriceps"]
    return np.broadcast_to(np.asarray(0.0 if current is None else current, float), rec.t_s.shape)


def quadriceps_charge_mc(rec: ema.EmaRecording) -> float:
    """Charge delivered to the quadriceps (mC): PW x current per pulse, summed over the pulses."""
    f = float(rec.metadata["frequency_hz"])
    return float(np.sum(rec.pw_q_us * _quadriceps_current_per_sample(rec)) * rec.dt_s * f * 1e-6)


def quadriceps_current_ma(rec: ema.EmaRecording) -> float | None:
    """The trial's quadriceps current (mA), weighted by the charge each pulse delivers (one current where it
    holds one); None where no pulse with a known current reached the quadriceps."""
    current = _quadriceps_current_per_sample(rec)
    weight = rec.pw_q_us * current
    return float(np.sum(weight * current) / np.sum(weight)) if np.sum(weight) > 0 else None


def score(model_deg: np.ndarray, rec: ema.EmaRecording) -> float:
    """Eq. 19 over the measured range, on the samples outside the reported angle gaps."""
    ok = rec.angle_measured()
    return nrmsd(model_deg[ok], rec.knee_angle_deg[ok])


def never_moving(rec: ema.EmaRecording) -> np.ndarray:
    """The model-free floor: the angle before the first pulse, held for the whole trial."""
    pulsed = np.flatnonzero((rec.pw_q_us > 0) | (rec.pw_h_us > 0))
    first = pulsed[0] if pulsed.size else rec.t_s.size
    n_rest = max(1, min(first, round(REST_S / rec.dt_s)))
    return np.full(rec.t_s.size, float(np.median(rec.knee_angle_deg[:n_rest])))


def refit_capacity(model, rec: ema.EmaRecording) -> tuple[float | None, float]:
    """The quadriceps capacity factor that best fits the recording alone (one parameter) for a model with an
    ``angle(rec, capacity)`` (``Model``, ``UpdatedHammerstein``), and its NRMSD; None (and the model's NRMSD
    as it is) where the recording never stimulates the quadriceps."""
    if not (rec.pw_q_us > 0).any():
        return None, score(model.angle(rec), rec)
    factor = _refit_factor(model, rec, None, rec.angle_measured())
    return factor, score(model.angle(rec, factor), rec)


def _ssr(model, rec: ema.EmaRecording, capacity: float, delay_s: float | None, ok: np.ndarray) -> float:
    """The squared residual of the model's angle at this capacity and quadriceps delay, over the measured samples."""
    return float(np.sum((model.angle(rec, capacity, delay_s)[ok] - rec.knee_angle_deg[ok]) ** 2))


def _refit_factor(model, rec: ema.EmaRecording, delay_s: float | None, ok: np.ndarray) -> float:
    """The capacity factor that best fits the recording at this quadriceps delay (None: the model's own; bounded,
    in ln factor)."""
    lo, hi = (math.log(b) for b in CAPACITY_BOUNDS)
    best = minimize_scalar(lambda log_factor: _ssr(model, rec, math.exp(log_factor), delay_s, ok), bounds=(lo, hi),
                           method="bounded", options={"xatol": 5e-3})
    return math.exp(best.x)


def _best_delay_s(model, rec: ema.EmaRecording, capacity: float, delays_s: np.ndarray, ok: np.ndarray) -> float:
    return float(delays_s[int(np.argmin([_ssr(model, rec, capacity, d, ok) for d in delays_s]))])


def refit_state(model, rec: ema.EmaRecording, capacity: float) -> tuple[float, float, float]:
    """The quadriceps capacity factor and delay (s) that best fit the recording alone, for a model with an
    ``angle(rec, capacity, delay_s)``, and its NRMSD: the delay on a grid over DELAY_BOUNDS_S at ``capacity``, the
    capacity refitted there (within CAPACITY_BOUNDS), then the delay to DELAY_STEP_S about it and the capacity
    again. A search, not a gradient: a muscle's delay beyond the other's moves its PW command by whole samples
    (``simulator.delayed_pw``), so the fit is flat between them."""
    ok = rec.angle_measured()
    coarse = np.linspace(*DELAY_BOUNDS_S, DELAY_GRID_POINTS)
    delay = _best_delay_s(model, rec, capacity, coarse, ok)
    factor = _refit_factor(model, rec, delay, ok)
    half = coarse[1] - coarse[0]
    fine = np.clip(np.arange(delay - half, delay + half + 1e-9, DELAY_STEP_S), *DELAY_BOUNDS_S)
    delay = _best_delay_s(model, rec, factor, np.unique(fine), ok)
    factor = _refit_factor(model, rec, delay, ok)
    return factor, delay, score(model.angle(rec, factor, delay), rec)


def trend_capacity(history: list[tuple[float, float | None, float]], charge_mc: float,
                   current_ma: float | None) -> float:
    """The capacity factor of a trial from the (charge before, quadriceps current, factor) the earlier trials
    taught: log f = a + b Q + g ln(I / I_first), a capacity that falls with the charge Q delivered so far
    (b <= 0: nothing recovers between trials) and grows with the current beyond what the identified charge
    exponent says (g >= 0, fitted once two currents are seen, and only where every current is known); robust to
    one odd trial (soft-L1), from TREND_MIN_TRIALS on, within TREND_REACH of the capacities taught; before,
    the last one (1 before any). A current of None (not known) leaves the current term out."""
    if len(history) < TREND_MIN_TRIALS:
        return history[-1][2] if history else 1.0
    q, cur, f = (np.array([np.nan if v is None else v for v in c], float) for c in zip(*history))
    known = current_ma is not None and current_ma > 0 and bool(np.all(cur > 0))  # NaN compares False
    with_current = known and np.unique(cur).size > 1
    cols = [np.ones_like(q), q / CHARGE_SCALE_MC] + ([np.log(cur / cur[0])] if with_current else [])
    x = np.array(cols).T
    lo = [-np.inf, -np.inf] + ([0.0] if with_current else [])
    hi = [np.inf, 0.0] + ([np.inf] if with_current else [])
    start = np.array([0.0, -0.1] + ([0.5] if with_current else []))
    fit = least_squares(lambda p: x @ p - np.log(f), start, bounds=(lo, hi), loss="soft_l1", f_scale=TREND_F_SCALE)
    row = [1.0, charge_mc / CHARGE_SCALE_MC] + ([math.log(current_ma / cur[0])] if with_current else [])
    value = math.exp(float(np.dot(fit.x, row)))
    lo_f, hi_f = max(f.min() / TREND_REACH, CAPACITY_BOUNDS[0]), min(f.max() * TREND_REACH, CAPACITY_BOUNDS[1])
    return float(np.clip(value, lo_f, hi_f))


@dataclass
class Walk:
    """What the walk carries from trial to trial: the charge delivered so far and what the trials taught each
    updated model (``UPDATED``: name -> (charge before, current, capacity factor) per teaching trial)."""

    charge_mc: float
    seed_refit: float = 1.0  # the seed's remedy: the last quadriceps capacity refitted on a trial
    histories: dict[str, list[tuple[float, float | None, float]]] = field(
        default_factory=lambda: {name: [] for name in UPDATED})
    delays_s: dict[str, list[float]] = field(default_factory=lambda: {name: [] for name in UPDATED})

    def forecast(self, current_ma: float | None, model: str = "forecast") -> float:
        """The capacity factor the trend gives a trial of this model at this point of the session
        (``trend_capacity``)."""
        return trend_capacity(self.histories[model], self.charge_mc, current_ma)

    def forecast_delay_s(self, model: str = "forecast", identified_s: float | None = None) -> float | None:
        """The quadriceps delay (s) the earlier trials taught this model: a constant of the leg, their median;
        before any, ``identified_s`` (the model's identified one; None: the model's own, unnamed)."""
        taught = self.delays_s[model]
        return float(np.median(taught)) if taught else identified_s

    def learn(self, current_ma: float | None, capacities: dict[str, float | None],
              delays_s: dict[str, float] | None = None) -> None:
        """A trial that teaches a capacity (and a delay) joins each model's trend (models given None learn nothing);
        only when every figure is finite, so no trial's failure reaches the next one's forecast."""
        known = {m: c for m, c in capacities.items() if c is not None}
        delays = {m: d for m, d in (delays_s or {}).items() if m in known}
        if not all(math.isfinite(v) for v in (self.charge_mc, *known.values(), *delays.values())):
            return
        for model, capacity in known.items():
            self.histories[model].append((self.charge_mc, current_ma, capacity))
        for model, delay in delays.items():
            self.delays_s[model].append(delay)


def walk_trial(model: Model, ham: UpdatedHammerstein, rec: ema.EmaRecording, walk: Walk,
               ding: Model | None = None) -> TrialResult:
    """Forecast, baselines and diagnosis of one later trial; then what it teaches joins ``walk``. ``ding``: Ding's
    muscle model identified on the same trials (None: its column is left empty)."""
    current = quadriceps_current_ma(rec)
    updated = {"forecast": model, "hammerstein_updated": ham, "ding_updated": ding}
    updated = {name: m for name, m in updated.items() if m is not None}
    capacities = {name: walk.forecast(current, name) for name in updated}
    delays = {name: walk.forecast_delay_s(name, m.identified_delay_s) for name, m in updated.items()}
    forecast, ham_forecast, ding_forecast = (capacities.get(n) for n in UPDATED)
    traces = {"t_s": rec.t_s, "pw_q_us": rec.pw_q_us, "pw_h_us": rec.pw_h_us,
              "measured": np.where(rec.angle_measured(), rec.knee_angle_deg, np.nan),  # gaps: not measured
              "never_moving": never_moving(rec), "no_update": model.angle(rec, 1.0),
              "seed_remedy": model.angle(rec, walk.seed_refit), "hammerstein": ham.angle(rec), "ding_updated": None,
              **{name: m.angle(rec, capacities[name], delays[name]) for name, m in updated.items()}}
    own_refit, _ = refit_capacity(model, rec)  # the seed's remedy: the capacity alone, at the identified delay
    peak = model.peak_recruitment(rec)
    teaches = own_refit is not None and peak >= MIN_RECRUITMENT
    # the same trials teach every updated model its capacity and delay, refitted together
    refits = {name: refit_state(m, rec, capacities[name]) for name, m in updated.items()} if teaches else {}
    if teaches:
        own, _, refit_nrmsd = refits["forecast"]
    else:
        own, refit_nrmsd = None, score(traces["forecast"], rec)
    ham_refit = refits["hammerstein_updated"][0] if teaches else None
    ding_refit = refits["ding_updated"][0] if "ding_updated" in refits else None
    leg, pw_q, pw_h, measured = model.for_diagnosis(rec, forecast, delays["forecast"])
    diag = diagnose(leg, rec.t_s, pw_q, pw_h, measured, recorded_pw=True)
    result = TrialResult(
        trial=Path(rec.path).stem, controller=rec.metadata["controller"], charge_before_mc=walk.charge_mc,
        nrmsd_pct={m: None if traces[m] is None else score(traces[m], rec) for m in MODELS},
        forecast_capacity=forecast,
        in_sample_capacity=forecast if own is None else own, peak_recruitment=peak,
        teaches_capacity=teaches, in_sample_nrmsd_pct=refit_nrmsd, effects=[e.to_json() for e in diag.effects],
        heldout_nominal_nrmsd_pct=diag.fit["heldout_nominal_nrmsd_pct"],
        heldout_corrected_nrmsd_pct=diag.fit["heldout_corrected_nrmsd_pct"], unexplained=diag.unexplained,
        explanation=diag.explanation, angle_gaps=len(rec.angle_gaps_s), quadriceps_current_ma=current,
        current_changes=recording_currents(rec)["quadriceps"] is None and current is not None,
        hammerstein_forecast_gain=ham_forecast, hammerstein_in_sample_gain=ham_refit or ham_forecast,
        ding_forecast_capacity=ding_forecast, ding_in_sample_capacity=ding_refit or ding_forecast,
        noise_floor_deg=diag.fit["noise_floor_deg"], traces={k: v for k, v in traces.items() if v is not None},
        delays_s={name: {"forecast": delays[name], "in_sample": refits[name][1] if teaches else None}
                  for name in updated})
    if teaches:
        walk.learn(current, {name: r[0] for name, r in refits.items()}, {name: r[1] for name, r in refits.items()})
    if own_refit is not None and math.isfinite(own_refit):
        walk.seed_refit = own_refit
    return result


def skip_reason(rec: ema.EmaRecording) -> str | None:
    """Why a later trial is not walked (forecast, diagnosed, counted): what the diagnosis refuses."""
    return refusal(rec.t_s, rec.pw_q_us, rec.pw_h_us)


def _progress(text: str) -> None:
    print(f"[realdata {time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


def _walk(model: Model, ham: UpdatedHammerstein, ding: Model | None, recs: list[ema.EmaRecording], walk: Walk,
          progress):
    """Every later trial in time order: walked, or skipped with the reason (its charge counted either way)."""
    trials, skipped = [], []
    for k, rec in enumerate(recs, start=1):
        progress(f"trial {k}/{len(recs)}: {Path(rec.path).name}")
        why = skip_reason(rec)
        if why is None:
            result = walk_trial(model, ham, rec, walk, ding)
            trials.append(result)
            progress(f"  forecast {result.nrmsd_pct['forecast']:.1f} %, never-moving "
                     f"{result.nrmsd_pct['never_moving']:.1f} %, effects {[e['effect'] for e in result.effects]}")
        else:
            skipped.append({"trial": Path(rec.path).stem, "reason": why})
            progress(f"  skipped: {why}")
        walk.charge_mc += quadriceps_charge_mc(rec)
    return trials, skipped


def opening_curves(recs: list[ema.EmaRecording]) -> int:
    """How many trials open the session with recruitment curves (controller rc-*): the leg is identified on them."""
    n_rc = next((k for k, r in enumerate(recs) if not r.metadata["controller"].startswith("rc")), len(recs))
    if n_rc == 0:
        raise UsageError(f"{Path(recs[0].path).name}: the session does not open with a recruitment-curve trial "
                         "(controller rc-*): nothing to identify the leg on")
    return n_rc


def run_session(recs: list[ema.EmaRecording], template: str = "S6L", progress=_progress, ding: bool = True) -> dict:
    """Identify on the opening recruitment-curve trials, then walk the rest in time order (module docstring).
    ``ding``: also identify and walk Ding's muscle model beside the paper's."""
    n_rc = opening_curves(recs)
    if n_rc == len(recs):
        raise UsageError("the session holds only recruitment-curve trials: nothing to forecast")
    progress(f"{len(recs)} trials; identifying the leg on the first {n_rc} (recruitment curves)")
    t0 = time.perf_counter()
    ident = identify(recs[:n_rc], template=template, progress=progress)
    model = Model(ident)
    progress("identifying the Hammerstein model on the same trials")
    ham = hammerstein.identify(recs[:n_rc], progress=progress)
    ding_ident = None
    if ding:
        progress("identifying Ding's muscle model on the same trials")
        ding_ident = identify(recs[:n_rc], template=template, muscle_model="ding", progress=progress)
    quad_rc = [r for r in recs[:n_rc] if (r.pw_q_us > 0).any()]
    walk = Walk(charge_mc=sum(quadriceps_charge_mc(r) for r in recs[:n_rc]),
                seed_refit=refit_capacity(model, quad_rc[-1])[0] if quad_rc else 1.0)
    trials, skipped = _walk(model, UpdatedHammerstein(ham), None if ding_ident is None else Model(ding_ident),
                            recs[n_rc:], walk, progress)
    if not trials:
        raise UsageError("no later trial can be walked: " + "; ".join(f"{s['trial']}: {s['reason']}" for s in skipped))
    walked = {t.trial for t in trials}
    recordings = [r for r in recs[n_rc:] if Path(r.path).stem in walked]
    account = joint_account(ident, walk.forecast_delay_s("forecast", model.identified_delay_s),
                            [JointTrial(t.trial, r, t.charge_before_mc) for t, r in zip(trials, recordings)
                             if (r.pw_q_us > 0).any()], progress)
    return {"ident": ident, "rc": recs[:n_rc], "recordings": recordings, "trials": trials, "skipped": skipped,
            "joint_account": account, "trial_spread": trial_spread(trials, recordings),
            "elapsed_s": time.perf_counter() - t0, "hammerstein": ham, "ding": ding_ident}


def session_parser(prog: str, description: str) -> ArgumentParser:
    """The options every command on a whole session takes: the folder of its logs, --out, --template, --frequency-hz."""
    parser = ArgumentParser(prog=prog, description=description)
    parser.add_argument("folder", type=Path, help="one session's .mat logs (names sort in time order)")
    parser.add_argument("--out", required=True, type=Path, help="output folder (created if missing)")
    parser.add_argument("--template", default="S6L", help="leg the identification starts from (default S6L)")
    parser.add_argument("--frequency-hz", type=float, default=ema.DEFAULT_FREQUENCY_HZ,
                        help="stimulation frequency of the logs (default 50: the lab's configuration)")
    return parser


def refuse_output_in_input(args) -> None:
    if args.folder.exists() and args.out.exists() and os.path.samefile(args.folder, args.out):
        raise UsageError(f"--out {args.out}: is the input folder; write the results elsewhere")


def main(argv=None) -> int:
    parser = session_parser("python -m fes_gym.realdata", "Identify a leg on a real session's recruitment curves, "
                            "then forecast and diagnose each later trial (EMA .mat logs).")
    parser.add_argument("--ding", action=argparse.BooleanOptionalAction, default=True,
                        help="also identify Ding's muscle model on the same trials and forecast with it by the same "
                             "rule, for the report's comparison of muscle models (default: yes)")
    args = parser.parse_args(argv)
    refuse_output_in_input(args)
    with Outputs() as outputs:
        outputs.folder(args.out, "--out")
        load_subject(args.template)  # a bad template fails before any log is read
        recs = load_session(args.folder, args.frequency_hz)
        session = run_session(recs, args.template, ding=args.ding)
        write_report(session, args.out, " ".join(["python -m fes_gym.realdata", *sys.argv[1:]]) if argv is None
                     else " ".join(["python -m fes_gym.realdata", *argv]), outputs)
    _progress(f"wrote {args.out}/README.md, session.json, identify.json and figures "
              f"({session['elapsed_s']:.0f} s)")
    return 0
