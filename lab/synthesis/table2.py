"""Table 2 in silico (Sect. 3.2): synthesise on the first-identified leg, apply the pattern to the
updated leg (the validation day), then update Fcm from that leg's response to a fixed identification
profile and re-synthesise with the updated model.

Decision (the paper is ambiguous on what its "updated model" NRMSD measures): in silico the updated
model *is* the validation-day leg once Fcm is fitted, so its prediction error would be ~0 by
construction. We report instead what the update buys: the pattern re-synthesised on the updated model,
applied to the validation-day leg, against the reference. When the fit leaves Fcm within
``UNCHANGED_TOL`` of the first value, the model is not changed (the paper's footnote d) and the
first pattern stands. The prediction errors (model vs "measured" angle) are reported as well.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from fes_gym import criteria
from fes_gym.model import LegParams
from fes_gym.simulator import simulate
from fes_gym.subjects import TABLE2_NRMSD_PCT, load_subject
from fes_gym.synthesis.strategies import REDUCED_SAMPLE_S, SynthesisResult, reduced, replay

UNCHANGED_TOL = 0.01  # relative Fcm change below which the model is kept (footnote d)
FCM_FIT_BOUNDS_N = (20.0, 1500.0)  # plausible search range of the 1-D fit


def paper_table2() -> dict[str, dict]:
    """The seed's Table 2 by leg: NRMSD (%) first-identified and updated (``TABLE2_NRMSD_PCT``) and the
    quadriceps Fcm (N) of each (the leg files')."""
    out = {}
    for name, (first_pct, updated_pct) in TABLE2_NRMSD_PCT.items():
        leg = load_subject(name)
        out[name] = {"nrmsd_first_pct": first_pct, "nrmsd_updated_pct": updated_pct,
                     "fcm_first_n": leg.fcm_first_n, "fcm_updated_n": leg.fcm_updated_n}
    return out


def identification_profile(dt_s: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Fixed quadriceps profile replayed at the start of the validation day (Sect. 3.2.2): 0.5 s rest,
    1 s ramp to 300 us, 1 s hold, 1 s ramp down, 1.5 s rest. A plausible stand-in for the identification
    paper's profile, which the seed does not give."""
    t = np.arange(round(5.0 / dt_s) + 1) * dt_s
    pw = 300.0 * np.clip(np.minimum(t - 0.5, 3.5 - t), 0.0, 1.0)
    return t, np.round(pw, 2)


def hold_at_pw_max_deg(leg: LegParams, hold_s: float = 6.0) -> float:
    """Knee angle after holding PW_max on the quadriceps for ``hold_s`` from rest (no fatigue): the
    most extension the leg can hold, so a reference below it is out of any controller's reach."""
    t = np.arange(round(hold_s / 0.01) + 1) * 0.01
    return float(simulate(leg, t, np.full(t.size, leg.pw_max_us)).theta_deg[-1])


def fit_fcm(model: LegParams, t_s: np.ndarray, pw_q_us: np.ndarray, measured_theta_deg: np.ndarray) -> float:
    """1-D least squares on the quadriceps Fcm: the model's response to the profile vs the measured one."""
    def sse(fcm_n):
        return float(np.sum((simulate(model.with_fcm(fcm_n), t_s, pw_q_us).theta_deg - measured_theta_deg) ** 2))

    res = minimize_scalar(sse, bounds=FCM_FIT_BOUNDS_N, method="bounded", options={"xatol": 0.01})
    return float(res.x)


@dataclass
class Table2Row:
    subject: str
    fcm_first_n: float
    fcm_day_n: float  # the validation-day leg (SPEC 3's "updated")
    fcm_fitted_n: float
    model_changed: bool
    nrmsd_first_pct: float  # first-model pattern on the validation-day leg vs reference
    nrmsd_updated_pct: float  # updated-model pattern on the validation-day leg vs reference
    nrmsd_first_design_pct: float  # first-model pattern on the first model (what the planner expected)
    prediction_first_pct: float  # first-model simulation vs measured, % of the reference range
    prediction_updated_pct: float  # updated-model simulation vs measured
    day_hold_at_pw_max_deg: float  # most extension the validation-day leg holds (hold_at_pw_max_deg)
    reference_min_deg: float
    success: bool

    @property
    def out_of_reach(self) -> bool:
        """The validation-day leg cannot hold the reference's lowest angle even at PW_max."""
        return self.day_hold_at_pw_max_deg > self.reference_min_deg


def table2_row(subject: str, *, sample_s: float = REDUCED_SAMPLE_S,
               pattern_first: SynthesisResult | None = None) -> tuple[Table2Row, SynthesisResult, SynthesisResult]:
    """One column of Table 2 for a leg; also returns the two patterns (first, updated model).
    ``pattern_first``: the reduced-system pattern of the first-identified leg, if already solved."""
    first = load_subject(subject, "first")
    day = load_subject(subject, "updated")
    amp = criteria.repetitive_amplitude_deg(first.name)
    pat_first = reduced(first, sample_s=sample_s) if pattern_first is None else pattern_first
    ref = pat_first.reference_deg
    t_id, pw_id = identification_profile()
    fcm_fit = fit_fcm(first, t_id, pw_id, simulate(day, t_id, pw_id).theta_deg)
    changed = abs(fcm_fit - first.fcm_first_n) > UNCHANGED_TOL * first.fcm_first_n
    updated = first.with_fcm(fcm_fit) if changed else first
    pat_updated = reduced(updated, sample_s=sample_s, amplitude_deg=amp) if changed else pat_first
    measured = replay(day, pat_first).theta_deg
    design = replay(first, pat_first).theta_deg
    span = np.ptp(ref)

    def prediction_pct(model_deg):  # model against the validation-day response, over the reference's range
        return float(np.sqrt(np.mean((model_deg - measured) ** 2)) / span * 100)

    row = Table2Row(
        subject=first.name, fcm_first_n=first.fcm_first_n, fcm_day_n=day.fcm_updated_n, fcm_fitted_n=fcm_fit,
        model_changed=bool(changed),
        nrmsd_first_pct=criteria.nrmsd(measured, ref),
        nrmsd_updated_pct=criteria.nrmsd(replay(day, pat_updated).theta_deg, ref),
        nrmsd_first_design_pct=criteria.nrmsd(design, ref),
        prediction_first_pct=prediction_pct(design),
        prediction_updated_pct=prediction_pct(replay(updated, pat_first).theta_deg),
        day_hold_at_pw_max_deg=hold_at_pw_max_deg(day), reference_min_deg=float(ref.min()),
        success=pat_first.success and pat_updated.success,
    )
    return row, pat_first, pat_updated


def rows_as_dicts(rows: list[Table2Row]) -> list[dict]:
    return [asdict(r) for r in rows]
