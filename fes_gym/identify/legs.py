"""The identified leg and how it predicts a recording: values into a leg, a recording's currents, rests."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from fes_gym.identify.parameters import (
    MUSCLES,
    SHARED_MUSCLE_PARAMETERS,
)
from fes_gym.io import (
    Protocol,
    measured_samples,
    read_protocol,
    recording_currents,
)
from fes_gym.model import LegParams
from fes_gym.model.muscles import muscle_model_of
from fes_gym.simulator import simulate


def rest_rms_deg(recs: list[Protocol], min_rest_s: float = 0.5) -> float | None:
    """RMS of the angle about its median over the samples before the first pulse, pooled over the recordings
    that rest at least min_rest_s first (None: none does)."""
    sq, n = 0.0, 0
    for r in recs:
        first = int(np.flatnonzero((r.pw_q_us > 0) | (r.pw_h_us > 0))[0])
        if r.t_s[first] - r.t_s[0] >= min_rest_s:
            a = r.knee_angle_deg[:first][measured_samples(r)[:first]]
            sq, n = sq + float(np.sum((a - np.median(a)) ** 2)), n + a.size
    return math.sqrt(sq / n) if n else None


def stimulates(rec: Protocol, muscle: str) -> bool:
    """Whether the recording delivers any pulse to the muscle."""
    return bool(((rec.pw_q_us if muscle == "quadriceps" else rec.pw_h_us) > 0).any())


def leg_with(template: LegParams, values: dict[str, float], reference_ma: dict[str, float | None] | None = None
             ) -> LegParams:
    """The template leg with the values of ``values`` (unknown names are ignored) and, where given, the
    currents its recruitment curves refer to: everything a fit finds, as the leg (SPEC 3)."""
    model = muscle_model_of(template)
    muscles = {}
    for m in MUSCLES:
        changes = {k: values[f"{m}.{k}"] for k in SHARED_MUSCLE_PARAMETERS if f"{m}.{k}" in values}
        if reference_ma is not None:
            changes["current_ma"] = reference_ma.get(m)
        muscles[m] = replace(getattr(template, m), **changes)
    joint = {k: values[k] for k in ("inertia_kgm2", "static_torque_nm", "viscosity_nms", "sensor_offset_deg")
             if k in values}
    leg = replace(template, **joint, **muscles)
    for m in MUSCLES:
        own = {k: values[f"{m}.{k}"] for k in model.fitted if f"{m}.{k}" in values}
        if own:
            leg = model.with_muscle_values(leg, m, own)
    fcm_q = leg.quadriceps.fcm_n
    return replace(leg, fcm_first_n=fcm_q, fcm_updated_n=fcm_q, fcm="first")


def recording_current_ma(rec: Protocol) -> dict[str, float | np.ndarray | None]:
    """Per muscle, the current of a recording as ``simulate`` takes it: one per sample where the recording
    carries one that changes (``current_ma``, e.g. an EMA log), else ``recording_currents``'."""
    per_sample = getattr(rec, "current_ma", None) or {}
    return {m: per_sample.get(m) if c is None and per_sample.get(m) is not None else c
            for m, c in recording_currents(rec).items()}


def model_angle(template: LegParams, values: dict[str, float], rec: Protocol,
                reference_ma: dict[str, float | None]) -> np.ndarray:
    """The identified model's angle for one recording, as its sensor reads it: ``simulate`` of the leg the
    values make (``leg_with``: delays, sensor zero and currents are the leg's, SPEC 3)."""
    leg = leg_with(template, values, reference_ma)
    return simulate(leg, rec.t_s, rec.pw_q_us, rec.pw_h_us, recorded_pw=True,
                    currents_ma=recording_current_ma(rec)).theta_deg


def template_values(template: LegParams) -> dict[str, float]:
    """Every parameter of ``PARAMETERS`` at the template's value (a seed leg: no delay, no offset, charge exponent)."""
    values = {"inertia_kgm2": template.inertia_kgm2, "static_torque_nm": template.static_torque_nm,
              "viscosity_nms": template.viscosity_nms, "sensor_offset_deg": template.sensor_offset_deg}
    model = muscle_model_of(template)
    for m in MUSCLES:
        mus = getattr(template, m)
        values.update({f"{m}.{k}": v for k, v in model.muscle_values(template, m).items()})
        values.update({f"{m}.{k}": getattr(mus, k) for k in SHARED_MUSCLE_PARAMETERS})
    return values


def reference_currents(recs: list[Protocol]) -> dict[str, float | None]:
    """Per muscle, the current of the first recording that stimulates it (None: none recorded)."""
    currents = [recording_currents(r) for r in recs]
    return {m: next((c[m] for c, r in zip(currents, recs) if c[m] is not None and stimulates(r, m)), None)
            for m in MUSCLES}


def rest_offset_deg(recs: list[Protocol], theta0_deg: float) -> float:
    """The sensor zero as the samples before the first pulse read it (median over recordings; 0 if none)."""
    rest = []
    for r in recs:
        first = np.flatnonzero((r.pw_q_us > 0) | (r.pw_h_us > 0))[0]
        if first > 0:
            rest.append(float(np.median(r.knee_angle_deg[:first])) - theta0_deg)
    return float(np.median(rest)) if rest else 0.0


def recording_names(recs: list[Protocol]) -> list[str]:
    """A short, unique name per recording: the file name, else its path, else its position."""
    names = [Path(r.path).name if r.path else f"recording {k + 1}" for k, r in enumerate(recs)]
    if len(set(names)) < len(names):
        names = [r.path or f"recording {k + 1}" for k, r in enumerate(recs)]
    return names if len(set(names)) == len(names) else [f"{k + 1}: {n}" for k, n in enumerate(names)]


def as_recording(item: Protocol | str | Path) -> Protocol:
    return item if isinstance(item, Protocol) else read_protocol(item, recording=True)


def leg_notes(base: LegParams, values: dict, fixed: dict, reference_ma: dict, names: list[str]) -> str:
    parts = [f"identified by fes_gym.identify from {', '.join(names)} (template {base.name})"]
    for m in MUSCLES:
        if f"{m}.delay_s" not in fixed:
            parts.append(f"{m} electromechanical delay {1e3 * values[m + '.delay_s']:.0f} ms")
        if reference_ma[m]:
            parts.append(f"{m} recruitment at {reference_ma[m]:g} mA")
    parts.append(f"sensor zero offset {values['sensor_offset_deg']:+.2f} deg (a measurement effect, in "
                 "sensor_offset_deg)")
    return "; ".join(parts)
