"""A pendulum test: recordings with no stimulation at all (the shank let fall from extension) identify the joint
alone (SPEC 7), from their free swings (``fes_gym.swings``): the stiffness about rest K (``static_torque_nm``),
the viscosity B and the sensor's zero; the muscles keep the template's values, and the inertia its
anthropometric value (a swing shows only K/J and B/J). ``fes_gym.identify.identify`` comes here when no
recording delivers a pulse.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from fes_gym.criteria import nrmsd
from fes_gym.identify import (
    MUSCLE_PARAMETERS,
    MUSCLES,
    PARAMETERS,
    IdentifyError,
    IdentifyResult,
    leg_with,
    measured_at_rest,
    recording_names,
    template_values,
)
from fes_gym.io import Protocol, measured_samples
from fes_gym.model import LegParams
from fes_gym.noise import noise_floor_deg
from fes_gym.swings import WHY_INERTIA, FreeSwing, find_free_swings, joint_from_swings, simulated_swing_deg

WHY_MUSCLES = "no recording stimulates it (a pendulum test identifies the joint alone): held at the template's value"


def _interval(values: list[float], centre: float) -> tuple[float, float] | None:
    """centre +- 1.96 standard errors of the swings' own values (None from one swing)."""
    if len(values) < 2:
        return None
    half = 1.96 * float(np.std(values, ddof=1)) / math.sqrt(len(values))
    return centre - half, centre + half


def _joint_intervals(swings: list[FreeSwing], inertia_kgm2: float, values: dict) -> dict:
    """95 % intervals of K, B and the sensor zero from the spread of the swings' linear-pendulum values, scaled
    to the estimate (the spread, not the model's correction, is what the swings leave uncertain)."""
    w_n = [2.0 * math.pi * s.measured.natural_hz for s in swings]
    k = [inertia_kgm2 * w**2 for w in w_n]
    b = [2.0 * s.measured.damping_ratio * inertia_kgm2 * w for s, w in zip(swings, w_n)]
    out = {}
    for name, each in (("static_torque_nm", k), ("viscosity_nms", b)):
        scaled = [v * values[name] / float(np.median(each)) for v in each]
        out[name] = _interval(scaled, values[name])
    out["sensor_offset_deg"] = _interval([s.measured.rest_deg for s in swings], values["sensor_offset_deg"])
    return out


def _model_angles(leg: LegParams, recs: list[Protocol], swings: dict[str, list[FreeSwing]], names: list[str]):
    """Per recording, the model's angle from each swing's recorded start to the next one's (or the end); NaN
    before the first, where a hand held the leg (nothing the joint alone predicts); at rest (as the sensor reads
    it) throughout a recording without a swing."""
    out = []
    for rec, name in zip(recs, names):
        rest_deg = math.degrees(leg.theta0_rad) + leg.sensor_offset_deg
        model = np.full(rec.t_s.size, math.nan if swings[name] else rest_deg)
        starts = [s.t_start_s for s in swings[name]] + [math.inf]
        for s, next_s in zip(swings[name], starts[1:]):
            window = (rec.t_s >= s.t_start_s) & (rec.t_s < next_s)
            model[window] = simulated_swing_deg(leg, rec.t_s[window], s.displacement_deg, s.velocity_deg_s)
        out.append(model)
    return out


def identify_joint(recs: list[Protocol], base: LegParams, *, name: str | None = None,
                   template: str = "") -> IdentifyResult:
    """The joint of ``base`` identified from the free swings of recordings without stimulation."""
    names = recording_names(recs)
    found = {}
    for rec, trial in zip(recs, names):
        if rec.knee_angle_deg is None:
            raise IdentifyError(f"{rec.path}: no 'knee_angle_deg' values: identification needs the measured angle")
        if np.ptp(rec.knee_angle_deg) <= 0:
            raise IdentifyError(f"{rec.path}: the knee angle never moves: nothing to identify from")
        found[trial] = find_free_swings(rec, trial)
    swings = [s for f in found.values() for s in f.swings]
    if not swings:
        why = "; ".join(f"{trial} at {t:.2f} s: {reason}" for trial, f in found.items() for t, reason in f.skipped)
        raise IdentifyError(f"no pulse delivered and no free swing found ({why or 'no rest of 1.5 s'}): nothing "
                            "to identify from")
    est = joint_from_swings(swings, base)
    values = template_values(base)
    values.update(static_torque_nm=est.static_torque_nm, viscosity_nms=est.viscosity_nms,
                  sensor_offset_deg=float(np.median([s.measured.rest_deg for s in swings]))
                  - math.degrees(base.theta0_rad))
    ci95 = {k: v for k, v in _joint_intervals(swings, est.inertia_kgm2, values).items() if v is not None}
    fixed = {"inertia_kgm2": WHY_INERTIA}
    fixed.update({f"{m}.{k}": WHY_MUSCLES for m in MUSCLES for k in MUSCLE_PARAMETERS})
    fixed.update({k: "one free swing: no interval (the value is that swing's)" for k in
                  ("static_torque_nm", "viscosity_nms", "sensor_offset_deg") if k not in ci95})
    leg = replace(leg_with(base, values), name=name or base.name, source="",
                  notes=f"joint identified by fes_gym.identify from {len(swings)} free swing(s) of "
                        f"{', '.join(names)} (a pendulum test; template {base.name}); {WHY_INERTIA}")
    models = _model_angles(leg, recs, {t: f.swings for t, f in found.items()}, names)
    masks = [measured_samples(r) & np.isfinite(m) for r, m in zip(recs, models)]  # over the swings
    per = {n: nrmsd(m[k], r.knee_angle_deg[k]) for n, m, r, k in zip(names, models, recs, masks)}
    return measured_at_rest(IdentifyResult(
        leg=leg, values=values, ci95=ci95, fixed=fixed, units={n: PARAMETERS[n][0] for n in PARAMETERS},
        correlations=[], nrmsd_pct=float(math.sqrt(np.mean(np.square(list(per.values()))))),
        per_recording_nrmsd_pct=per,
        noise_floor_deg=float(np.median([noise_floor_deg(r.knee_angle_deg[k]) for r, k in zip(recs, masks)])),
        rest_rms_deg=None, sensor_offset_deg=values["sensor_offset_deg"],
        reference_current_ma={m: None for m in MUSCLES}, model_deg=models, recordings=[r.path for r in recs],
        template=template or base.name, nfev=est.iterations * len(swings),
        message=f"pendulum test: the joint from {len(swings)} free swing(s), the muscles held; NRMSD over the "
                "swings (from each one's start)"), recs, [found[n].swings for n in names])
