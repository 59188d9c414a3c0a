"""Mismatch diagnosis: where a recording departs from the nominal model, which physics explains it,
the fitted correction, and how much better it predicts (SPEC §6).

The steps: simulate the nominal leg under the recorded stimulation; estimate the noise floor from the
residual's high band; locate the windows where the residual stands above it and describe its
signature; fit every candidate of ``effects.CANDIDATES`` on the first 70 % of the recording and score
it on the whole (``selection``); name the best that the evidence supports over ``none`` (its BIC gain on
the fitted part, its chi^2 gain on the held-out part, never fitted, and a held-out NRMSD at least 10 % below
the nominal model's), then a pair only where the same evidence supports it over each of its singles (no
size floors: thresholds calibrated on the benchmark, ``calibration``); put the result in words (``words``)
and in SPEC §6's form (``results``).

The measurement chain may lag: the seed's 4th-order 30 Hz Butterworth, applied causally rather than
forward-backward, delays the recorded angle by its group delay (9.5 ms at 100 Hz). So every model
without an electromechanical delay carries a measurement lag in [0, 1.25 x that group delay], fitted
(profiled out) on the fitted part, and a delay is named electromechanical only when it beats what the
sensor alone could do. The noise spectrum's shape tells how the filter was applied
(``signals.sensor_filter``); when causally, its group delay is taken off the fitted delay to report
the electromechanical one.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from fes_gym.criteria import nrmsd
from fes_gym.diagnose.discover import discover, discovered_words
from fes_gym.diagnose.effects import ALIKE, CANDIDATES, PHYSICS
from fes_gym.diagnose.long import Whole, analysed_samples, extend, windowing_words
from fes_gym.diagnose.results import CandidateFit, Diagnosis, Fit, FoundEffect, Gain, Selection
from fes_gym.diagnose.selection import (
    Problem,
    fit_effects,
    fit_pairs,
    gain,
    own_lag,
    pair_gain,
)
from fes_gym.diagnose.signals import (
    SensorFloor,
    lowpass,
    noise_floor,
    sensor_filter,
    sensor_floor,
    slow_noise_ratio,
    windows,
)
from fes_gym.diagnose.signature import describe_signature, signature
from fes_gym.diagnose.words import explain, remaining_words
from fes_gym.io import true_runs
from fes_gym.model import LegParams
from fes_gym.simulator import nominal_frame, pw_above_limit_us, simulate

# The evidence a model needs over a simpler one it contains (chi^2 units of the white noise variance), on the
# fitted part (BIC) and on the held-out part (never fitted); calibrated on the benchmark's null and single-effect
# cases: results/diagnosis/calibration.md (python -m lab.diagnose.calibration)
FIRST_BIC_GAIN = 30.0  # a first effect over `none`
FIRST_HELDOUT_GAIN = 10.0
PAIR_BIC_GAIN = 30.0  # a pair over each of its singles
PAIR_HELDOUT_GAIN = 10.0
PAIR_MIN_REMOVED_PCT = 50.0  # ... removing at least half of what the first leaves above the noise (else the
# second effect is a part of structure that remains: physics outside the vocabulary, left to the discovery)
HELDOUT_FALL = 0.1  # and a named model's held-out NRMSD at least 10 % below the nominal model's
PAIR_ANCHORS = 2  # pairs tried: every pair that contains one of the two best singles (by score), the first
# supported single, or the single that best fits the fitted part (it may extrapolate badly for want of the second)
UNEXPLAINED_RMS_RATIO = 1.5  # corrected residual RMS above 1.5 x noise floor ...
UNEXPLAINED_SMOOTH_RATIO = 2.5  # ... or its slow part above 2.5 x the smoothed noise: structure remains
# the best single's residual RMS above this x the noise floor: the model's own error, not the sensor's noise, sets
# the residual, so chi^2 gains against the noise overstate the evidence and an effect is named only where its
# intervals (inflated by the residual's own correlation) exclude its absence (``Effect.indistinct``); a plausible
# value (real trials: 10-1000x; correct models on generated recordings: ~1x)
MODEL_ERROR_RATIO = 3.0
AMBIGUOUS_GAIN = 10.0  # another single effect whose chi^2 is within this of the first's fits as well
COLOURED_RATIO = 2.0  # rests with more than 2x the slow residual white noise leaves: the noise is coloured, and
# chi^2 is counted in units of its slow variance (what a model could fit of it is noise, not physics)


def _ranked(ssr: dict[tuple[str, ...], float], chosen: tuple[str, ...], noise_ssr_deg2: float):
    """Each chosen effect's share of the mismatch above the noise, and the effects by share."""
    shares = _shares_pct(ssr, chosen, max(ssr[()] - noise_ssr_deg2, 1e-9)) if chosen else {}
    return shares, sorted(chosen, key=lambda e: -shares[e])


def _shares_pct(ssr: dict[tuple[str, ...], float], chosen: tuple[str, ...], mismatch: float) -> dict[str, float]:
    """Share of the mismatch each effect explains (Shapley split over the effects of the final model)."""
    if len(chosen) == 1:
        return {chosen[0]: 100.0 * (ssr[()] - ssr[chosen]) / mismatch}
    a, b = chosen
    both = ssr[chosen]
    return {
        a: 50.0 * ((ssr[()] - ssr[(a,)]) + (ssr[(b,)] - both)) / mismatch,
        b: 50.0 * ((ssr[()] - ssr[(b,)]) + (ssr[(a,)] - both)) / mismatch,
    }


def first_supported(bic: float, heldout: float, heldout_ratio: float, bic_needed: float = FIRST_BIC_GAIN,
                    heldout_needed: float = FIRST_HELDOUT_GAIN) -> bool:
    """Whether a model's gains over ``none`` name it: BIC and held-out chi^2 gains above the thresholds, and its
    held-out NRMSD ``heldout_ratio`` x the nominal's at most 1 - HELDOUT_FALL (the calibration varies them)."""
    return bic > bic_needed and heldout > heldout_needed and heldout_ratio <= 1.0 - HELDOUT_FALL


def pair_supported(bic: float, heldout: float, over_first: float, removed_pct: float,
                   bic_needed: float = PAIR_BIC_GAIN, heldout_needed: float = PAIR_HELDOUT_GAIN,
                   removed_needed_pct: float = PAIR_MIN_REMOVED_PCT) -> bool:
    """Whether a pair's gains over each of its singles name it (its gain over ``none`` passing
    ``first_supported`` too): BIC and held-out chi^2 gains above the thresholds, a better score than the first
    effect's (``over_first`` > 0) and at least ``removed_needed_pct`` of what the first leaves removed."""
    return bic > bic_needed and heldout > heldout_needed and over_first > 0 and removed_pct >= removed_needed_pct


def _first_supported(g: Gain) -> bool:
    return first_supported(g.bic, g.heldout, g.heldout_ratio)


def _shortfall(g: Gain, bic_needed: float, heldout_needed: float, fall: bool) -> str:
    """Why a gain is not evidence enough, in words (the first criterion it misses)."""
    if fall and g.heldout_ratio > 1.0 - HELDOUT_FALL:
        change = (f"only {100 * (1 - g.heldout_ratio):.0f} % below" if g.heldout_ratio < 1.0
                  else f"{100 * (g.heldout_ratio - 1):.0f} % above")
        return f"its held-out NRMSD is {change} the nominal model's (a named effect needs {100 * HELDOUT_FALL:.0f} %)"
    if g.heldout <= heldout_needed:
        return f"it predicts the held-out part no better (chi^2 gain {g.heldout:.0f}, needs > {heldout_needed:g})"
    return f"its BIC gain on the fitted part is {g.bic:.0f} (needs > {bic_needed:g})"


def _pair_shortfall(sel: Selection, pair: tuple[str, str]) -> str:
    """Why a pair that scores better than the first is not evidence enough, in words."""
    if not _first_supported(sel.pairs_vs_none[pair]):
        return _shortfall(sel.pairs_vs_none[pair], FIRST_BIC_GAIN, FIRST_HELDOUT_GAIN, True)
    if not (sel.pairs[pair].bic > PAIR_BIC_GAIN and sel.pairs[pair].heldout > PAIR_HELDOUT_GAIN):
        return _shortfall(sel.pairs[pair], PAIR_BIC_GAIN, PAIR_HELDOUT_GAIN, False) + " over one of its singles"
    return (f"it removes only {sel.pairs_removed_pct[pair]:.0f} % of what {sel.first or 'the nominal model'} leaves "
            f"above the noise (needs {PAIR_MIN_REMOVED_PCT:g} %)")


def _selection_words(sel: Selection, singles: list[str], chosen: tuple[str, ...]) -> str:
    """The best-scoring models the evidence did not support, and why."""
    text = ""
    top = singles[0] if singles else ""
    if top in sel.not_credible and top not in chosen:
        why = "; ".join(f"{n} {reason}" for n, reason in sel.not_credible[top].items())
        text += (f" {top} scores best of the single effects but is not named, since its fit says nothing of the leg "
                 f"({why}).")
    elif top and top not in chosen and top != sel.first and sel.singles[top].bic > FIRST_BIC_GAIN:
        text += (f" {top} scores best of the single effects but is not named: "
                 f"{_shortfall(sel.singles[top], FIRST_BIC_GAIN, FIRST_HELDOUT_GAIN, True)}.")
    better = [k for k, v in sel.pairs_over_first.items() if v > 0 and k != chosen]
    if len(chosen) <= 1 and better:
        pair = max(better, key=lambda k: sel.pairs_over_first[k])
        why = _pair_shortfall(sel, pair)
        text += (f" {' + '.join(pair)} scores better than {sel.first + ' alone' if sel.first else 'the nominal model'}"
                 f" but is not named: {why}.")
    return text


def _singles_gains(prob: Problem, fits: dict[tuple[str, ...], Fit], models: list[tuple[str, ...]],
                   nominal_heldout_ssr: float) -> dict[tuple[str, ...], Gain]:
    """Each model's gain over ``none``, its held-out ratio against the nominal model as simulated."""
    return {k: replace(gain(prob, fits[k], fits[()]),
                       heldout_ratio=math.sqrt(fits[k].ssr_heldout_deg2 / max(nominal_heldout_ssr, 1e-300)))
            for k in models}


def _select(prob: Problem, fits: dict[tuple[str, ...], Fit], singles: list[str], noise_rms_deg: float,
            nominal_heldout_ssr: float) -> tuple[tuple[str, ...], Selection]:
    """The model named: the best single (by score) that the evidence supports over ``none``, then the best pair
    that the evidence supports over ``none`` and over each of its singles and that beats that single's score
    (or ``none``'s, when no single is supported: each effect of a pair may extrapolate badly alone)."""
    sel = Selection(singles={k[0]: g for k, g in _singles_gains(prob, fits, [(e,) for e in singles],
                                                                nominal_heldout_ssr).items()})
    model_error = math.sqrt(fits[(singles[0],)].ssr_deg2 / prob.n) > MODEL_ERROR_RATIO * noise_rms_deg
    sel.not_credible = {e: why for e in singles if (why := _not_credible(e, fits[(e,)], fits[()], prob, model_error))}
    sel.first = next((e for e in singles if _first_supported(sel.singles[e]) and e not in sel.not_credible), "")
    chosen = (sel.first,) if sel.first else ()
    excess = fits[chosen or (singles[0],)].ssr_deg2 - prob.n * noise_rms_deg**2
    left = max(fits[chosen].ssr_deg2 - prob.n * noise_rms_deg**2, 1e-9)  # what the pair may remove
    # a second effect can gain at most what the first leaves above the noise: skip when that is too little, or
    # when no single finds structure on the fitted part
    sel.pairs_tried = (excess / prob.var_white > PAIR_BIC_GAIN + PAIR_HELDOUT_GAIN
                       and max(g.bic for g in sel.singles.values()) > FIRST_BIC_GAIN)
    if sel.pairs_tried:
        best_fit = min(singles, key=lambda e: fits[(e,)].ssr_fit_deg2)
        fit_pairs(prob, fits, list(dict.fromkeys([*singles[:PAIR_ANCHORS], *chosen, best_fit])))
        pairs = [k for k in fits if len(k) == 2]
        sel.pairs = {k: pair_gain(prob, fits, k) for k in pairs}
        sel.pairs_vs_none = _singles_gains(prob, fits, pairs, nominal_heldout_ssr)
        sel.pairs_over_first = {k: fits[chosen].score - fits[k].score for k in pairs}
        sel.pairs_removed_pct = {k: 100.0 * (fits[chosen].ssr_deg2 - fits[k].ssr_deg2) / left for k in pairs}
        supported = [k for k in pairs if _first_supported(sel.pairs_vs_none[k])
                     and not _pair_not_credible(fits[k], fits[()], prob, model_error)
                     and pair_supported(sel.pairs[k].bic, sel.pairs[k].heldout, sel.pairs_over_first[k],
                                        sel.pairs_removed_pct[k])]
        chosen = min(supported, key=lambda k: fits[k].score) if supported else chosen
    chi2 = {k: f.ssr_deg2 / prob.var_white for k, f in fits.items()}
    for alike, (first_named, _) in ALIKE.items():
        if len(chosen) == 1 and chosen[0] in alike and chosen[0] != first_named \
                and first_named not in sel.not_credible and chi2[(first_named,)] - chi2[chosen] < AMBIGUOUS_GAIN:
            chosen = (first_named,)  # not separable here (one PW level): the seed's own finding comes first
    return chosen, sel


def _nrmsd(model_deg: np.ndarray, measured_deg: np.ndarray) -> float:
    """Eq. 19 of model against measurement, normalised by the measured range (as the seed's Table 2);
    0 for a recording that does not move."""
    return round(nrmsd(model_deg, measured_deg), 3) if np.ptp(measured_deg) > 0 else 0.0


def _pct(dev_deg: float, measured_deg: np.ndarray) -> float:
    """An RMS deviation (deg) as a share of the measured range: the NRMSD of a model off by it throughout."""
    return _nrmsd(np.asarray(measured_deg) + dev_deg, measured_deg)


def _report_params(effect: str, fit: Fit, leg: LegParams) -> dict[str, float]:
    return {k: round(float(v), 4) for k, v in CANDIDATES[effect].report(fit, leg).items()}


def _candidates(fits: dict[tuple[str, ...], Fit], nominal_deg: np.ndarray, meas: np.ndarray, n_fit: int,
                leg: LegParams) -> list[CandidateFit]:
    """Every model tried, best first; ``none`` (the nominal model as simulated) scores 0."""
    nom_fit, nom_held = _parts(nominal_deg, meas, n_fit)
    out = [CandidateFit("none", 0.0, nom_held, nom_fit, {})]
    for k, f in fits.items():
        if k:
            f_fit, f_held = _parts(f.theta_deg, meas, n_fit)
            out.append(CandidateFit("+".join(k), round(fits[()].score - f.score, 1), f_held, f_fit,
                                    {e: _report_params(e, f, leg) for e in k}))
    return sorted(out, key=lambda c: -c.score)


def _figures(prob: Problem, final: Fit, whole: Whole, floor: SensorFloor, filter_kind: str, filter_misfit: float,
             colour: float):
    """SPEC §6's ``fit`` block: NRMSD of nominal and corrected models on both parts of the whole recording,
    the sensor's floor (``noise_floor_deg``, what ``unexplained`` is judged against; the band's and the rests'
    estimates beside it), and the measurement chain as read."""
    meas, n_fit = whole.measured_deg, prob.n_fit
    (nom_fit, nom_held), (cor_fit, cor_held) = (_parts(whole.nominal_deg, meas, n_fit),
                                                _parts(whole.corrected_deg, meas, n_fit))
    return {
        "nominal_nrmsd_pct": nom_fit,
        "corrected_nrmsd_pct": cor_fit,
        "heldout_nominal_nrmsd_pct": nom_held,
        "heldout_corrected_nrmsd_pct": cor_held,
        "noise_floor_deg": round(floor.rms_deg, 4),
        "noise_floor_band_deg": round(floor.band.rms_deg, 4),
        "rest_noise": floor.rest.to_json() if floor.rest else None,
        "measurement_lag_ms": round(1e3 * final.lag_s, 2),
        "measurement_filter": filter_kind,
        "measurement_filter_misfit_db": round(filter_misfit, 2) if math.isfinite(filter_misfit) else None,
        "measurement_filter_lag_ms": round(1e3 * prob.sensor_lag_s, 2),
        "noise_floor_nrmsd_pct": _pct(floor.rms_deg, meas[:n_fit]),
        "heldout_noise_floor_nrmsd_pct": _pct(floor.rms_deg, meas[n_fit:]),
        "slow_noise_ratio": round(colour, 2),
    }


def _parts(model_deg: np.ndarray, meas: np.ndarray, n_fit: int) -> tuple[float, float]:
    """NRMSD on the fitted part and on the held-out part."""
    return _nrmsd(model_deg[:n_fit], meas[:n_fit]), _nrmsd(model_deg[n_fit:], meas[n_fit:])


def _not_credible(effect: str, fit: Fit, none_fit: Fit, prob: Problem, model_error: bool = False) -> dict[str, str]:
    """Why the fit of ``effect`` says nothing of the leg, per parameter: it sits at a limit of its range that the
    physics does not set (``Effect.at_bound``: the form cannot hold the data), its 95 % interval is wider than
    the whole range (``Effect.unidentified``: the recording does not pin it), where the model's own error dominates
    (``model_error``, ``MODEL_ERROR_RATIO``) every interval of the parameters that make it holds their value without
    it (``Effect.indistinct``), or the recording does not show what makes the effect itself (``Effect.unsupported``,
    against ``none_fit``). Such an effect is never named."""
    c, p, ci = CANDIDATES[effect], fit.params[effect], fit.intervals.get(effect, {})
    bounds = {n: (lo, hi) for n, lo, hi in zip(c.names, c.lower, c.upper)}
    why = {n: f"{p[n]:.4g} at the edge of its allowed range {bounds[n][0]:g} to {bounds[n][1]:g}"
           for n in c.at_bound(p)}
    for n in c.unidentified(ci):
        why.setdefault(n, f"95 % interval [{ci[n][0]:.3g}, {ci[n][1]:.3g}], wider than its allowed range "
                          f"{bounds[n][0]:g} to {bounds[n][1]:g}")
    for n in c.indistinct(ci) if model_error else ():
        why.setdefault(n, f"95 % interval [{ci[n][0]:.3g}, {ci[n][1]:.3g}] holds {c.null[n]:g}, its value without the "
                          "effect")
    for n, reason in c.unsupported(fit, none_fit, prob).items():
        why.setdefault(n, reason)
    return why


def _pair_not_credible(fit: Fit, none_fit: Fit, prob: Problem, model_error: bool) -> bool:
    """A pair one of whose effects says nothing of the leg is not named either (``_not_credible``)."""
    return any(_not_credible(e, fit, none_fit, prob, model_error) for e in fit.effects)


def _ranges_and_intervals(effect: str, fit: Fit, leg: LegParams) -> tuple[dict, dict]:
    """Per fitted parameter, the range the fit allowed and its 95 % interval (None: none computed), both moved
    as the report moves the value (a delay is reported less the sensor filter's lag)."""
    c = CANDIDATES[effect]
    fitted, reported = fit.params[effect], c.report(fit, leg)
    ranges, intervals = {}, {}
    for name, lo, hi in zip(c.names, c.lower, c.upper):
        shift = float(reported.get(name, fitted[name]) - fitted[name])
        ranges[name] = [round(lo + shift, 4), round(hi + shift, 4)]
        ci = fit.intervals.get(effect, {}).get(name)
        intervals[name] = None if ci is None else [round(ci[0] + shift, 4), round(ci[1] + shift, 4)]
    return ranges, intervals


def _found(ranked: list[str], final: Fit, shares: dict[str, float], leg: LegParams,
           hamstrings: bool) -> list[FoundEffect]:
    """SPEC §6's ``effects``: the physics found, ranked (``none`` when there is none: a measurement effect is
    never the physics left out), then the measurement effects."""
    found = [FoundEffect(CANDIDATES[e].effect, _report_params(e, final, leg), round(max(0.0, min(100.0, shares[e])), 1),
                         CANDIDATES[e].muscle(final.params[e], hamstrings), CANDIDATES[e].kind,
                         *_ranges_and_intervals(e, final, leg)) for e in ranked]
    physics = [f for f in found if f.kind == PHYSICS]
    return (physics or [FoundEffect("none", {}, 0.0)]) + [f for f in found if f.kind != PHYSICS]


def _spans(t: np.ndarray, mask: np.ndarray) -> list[list[float]]:
    """[start_s, end_s] of each run of True in ``mask``."""
    return [[round(float(t[a]), 3), round(float(t[b - 1]), 3)] for a, b in true_runs(mask)]


def _clean(t: np.ndarray, measured_deg: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray, rest_deg: float):
    """The recording with what the effects that are not fitted found taken out: outliers replaced by their
    neighbours, a stretch to leave out of every fit (an unstimulated movement) bridged by a straight line as an
    angle gap is; the samples left out; and per effect found, its parameters and the stretches it left out."""
    found = {}
    left_out = np.zeros(t.size, bool)
    for name, e in CANDIDATES.items():
        if not e.fitted:
            measured_deg, params = e.clean(t, measured_deg, pw_q_us, pw_h_us, rest_deg)
            gone = np.isnan(measured_deg)
            if gone.any():
                measured_deg = np.where(gone, np.interp(t, t[~gone], measured_deg[~gone]), measured_deg)
                left_out |= gone
            if params:
                found[name] = (params, _spans(t, gone))
    return measured_deg, left_out, found


def _pinned(found: dict) -> set[str]:
    """The fitted candidates that what was found before the fit pins (``Effect.replaces``): not tried again."""
    return {CANDIDATES[name].replaces for name in found} - {""}


def _cleaned_effects(found: dict[str, tuple[dict[str, float], list[list[float]]]], raw_deg: np.ndarray, prob: Problem,
                     nominal_deg: np.ndarray, noise_rms_deg: float) -> tuple[list[FoundEffect], str]:
    """The effects found before the fit, with the share of the raw mismatch they remove (the samples left out
    weigh nothing after), the stretches they left out of the fit, and their words."""
    ssr_raw = float(((raw_deg - nominal_deg) ** 2).sum())
    ssr_clean = float((((prob.measured - nominal_deg) * prob.counted) ** 2).sum())
    share = 100.0 * (ssr_raw - ssr_clean) / max(ssr_raw - prob.n * noise_rms_deg**2, 1e-9)
    out = [FoundEffect(CANDIDATES[name].effect, {k: round(v, 4) for k, v in p.items()},
                       round(max(0.0, min(100.0, share)), 1), None, CANDIDATES[name].kind,
                       ranges={n: [lo, hi] for n, lo, hi in zip(c.names, c.lower, c.upper)},
                       intervals=c.intervals(p), windows=spans)
           for name, (p, spans) in found.items() for c in (CANDIDATES[name],) if c.reported(p)]
    return out, "".join(CANDIDATES[name].words(p) for name, (p, _) in found.items() if CANDIDATES[name].reported(p))


def _caveats(chosen: tuple[str, ...], ranked: list[str], ambiguous: list[str], prob: Problem, final: Fit) -> str:
    """What the answer cannot separate, and the measurement chain's lag, in words."""
    text = ""
    if ambiguous:
        why = next((f" ({w})" for alike, (_, w) in ALIKE.items() if {ranked[0], *ambiguous} <= alike), "")
        text += (" This recording cannot tell it apart from " + " or ".join(ambiguous) + ", which fits as well"
                 + why + ": a protocol with more varied stimulation would.")
    if prob.sensor_lag_s > 0 and own_lag(chosen):
        text += (f" The noise spectrum shows the 30 Hz anti-noise filter applied causally: its "
                 f"{1e3 * prob.sensor_lag_s:.1f} ms lag is not counted in the electromechanical delay.")
    if final.lag_s > 2e-3:
        text += (f" The recorded angle lags every model by {1e3 * final.lag_s:.0f} ms, no more than the "
                 "30 Hz anti-noise filter adds when applied causally: treated as the sensor's lag, not as physiology.")
    return text


def _physics(chosen: tuple[str, ...]) -> bool:
    return any(CANDIDATES[e].kind == PHYSICS for e in chosen)


def _against_slow_noise(prob: Problem, fits: dict[tuple[str, ...], Fit], chosen: tuple[str, ...], factor: float,
                        noise_rms_deg: float, nominal_heldout_ssr: float,
                        sel: Selection) -> tuple[tuple[str, ...], Selection]:
    """The rests hold slow residual beyond white noise: either the noise is coloured or the model errs there
    too. Chosen again with chi^2 in that slow variance: if no physics is then needed, the noise explains the
    mismatch (that answer, judged so, is kept); if physics still is, the model's error is real and the first
    answer stands (scores as they were)."""
    before = {k: f.score for k, f in fits.items()}
    var = prob.var_white
    _rescore(prob, fits, factor)
    again, sel_again = _select(prob, fits, sorted(prob.candidates, key=lambda e: fits[(e,)].score), noise_rms_deg,
                               nominal_heldout_ssr)
    if not _physics(again):
        return again, sel_again
    _rescore(prob, fits, 1.0 / factor)
    prob.var_white = var
    for k, s in before.items():
        fits[k].score = s
    return chosen, sel


def _rescore(prob: Problem, fits: dict[tuple[str, ...], Fit], factor: float) -> None:
    """Count chi^2 in units ``factor`` x larger: the fits' scores and every later fit's (``prob.var_white``)."""
    for f in fits.values():
        f.score += f.ssr_deg2 / (prob.var_white * factor) - f.ssr_deg2 / prob.var_white
    prob.var_white *= factor


def _unexplained(whole: Whole, floor: SensorFloor) -> bool:
    """Whether structure beyond what the sensor does alone remains after the correction, over the whole
    recording: the residual's RMS against the sensor's floor, its slow part against the floor's slow part."""
    rc = whole.measured_deg - whole.corrected_deg
    smooth_rms = float(np.sqrt(np.mean(lowpass(rc, floor.band.fs_hz) ** 2)))
    return bool(np.sqrt(np.mean(rc**2)) > UNEXPLAINED_RMS_RATIO * floor.rms_deg
                or smooth_rms > UNEXPLAINED_SMOOTH_RATIO * floor.slow_deg())


MIN_RECORDING_S = 3.0  # a shorter recording leaves too little to fit and hold out
MAX_SAMPLE_INTERVAL_S = 0.05  # the noise-spectrum and residual filters need the angle at 20 Hz or faster


def refusal(t_s, pw_q_us, pw_h_us, measured_deg=None) -> str | None:
    """Why a recording cannot be diagnosed (sampled too slowly, too short, no pulse, given ``measured_deg`` an angle
    that never moves), or None."""
    t = np.asarray(t_s, float)
    dt = (t[-1] - t[0]) / (t.size - 1) if t.size > 1 else math.inf
    if dt > MAX_SAMPLE_INTERVAL_S:
        return (f"sampled every {dt:.6g} s; the diagnosis needs at least {1 / MAX_SAMPLE_INTERVAL_S:g} Hz (the "
                "paper's recordings: 100 Hz)")
    if t[-1] - t[0] < MIN_RECORDING_S:
        return f"recording lasts {t[-1] - t[0]:g} s; need at least {MIN_RECORDING_S:g} s"
    if not (np.asarray(pw_q_us) > 0).any() and not (pw_h_us is not None and (np.asarray(pw_h_us) > 0).any()):
        return "no pulse delivered (every PW is 0): nothing to diagnose"
    if measured_deg is not None and np.ptp(measured_deg) == 0:  # every NRMSD (Eq. 19) was reported as 0.00 %
        return (f"the knee angle never moves (constant at {float(measured_deg[0]):g} deg, a stuck sensor?): nothing "
                "to diagnose")
    return None


def diagnose(leg: LegParams, t_s, pw_q_us, pw_h_us, measured_deg, *, recorded_pw: bool = False,
             progress: Callable[[str], None] | None = None) -> Diagnosis:
    """Diagnose one recording against ``leg`` (the model as identified).

    ``recorded_pw``: the PW is what another stimulator delivered and may reach 1000 us (SPEC §1); it is taken
    as recorded and the answer says so when it exceeds the leg's PW_max. A recording longer than
    ``long.LONG_RECORDING_S`` is analysed on its first part and the chosen model run over the whole (``long``);
    ``progress`` (a callable taking one line) hears of each stage then. An identified leg's delays and sensor zero
    are taken off first (``simulator.nominal_frame``): an effect named is one beyond what the leg holds."""
    t0 = time.perf_counter()
    leg, t_all, pw_q_all, pw_h_all, raw_all, meas_all, left_out, cleaned = _arrays(leg, t_s, pw_q_us, pw_h_us,
                                                                                   measured_deg)
    n = analysed_samples(t_all, progress)
    t, pw_q, pw_h, raw, meas = (a[:n] for a in (t_all, pw_q_all, pw_h_all, raw_all, meas_all))
    fs = (t.size - 1) / (t[-1] - t[0])
    nominal_run = simulate(leg, t, pw_q, pw_h, recorded_pw=recorded_pw)
    r0 = meas - nominal_run.theta_deg
    noise = noise_floor(r0, fs, leg.frequency_hz)
    filter_kind, filter_misfit = sensor_filter(r0, fs, leg.frequency_hz)
    prob = Problem(leg, t, pw_q, pw_h, meas, noise, filter_kind, left_out[:n], pinned=_pinned(cleaned))
    nominal_heldout_ssr = float((((meas - nominal_run.theta_deg) * prob.counted)[prob.n_fit:] ** 2).sum())
    fits, singles, chosen, colour, sel = _choose(prob, t, meas, pw_q, pw_h, noise, nominal_heldout_ssr)
    coloured = colour > COLOURED_RATIO and not _physics(chosen)  # the slow residual is the sensor's noise
    final = fits[chosen]
    whole = _whole(leg, (t_all, pw_q_all, pw_h_all, meas_all), left_out, prob, fits[()], final,
                   nominal_run.theta_deg, recorded_pw, progress)
    ssr = {k: f.ssr_deg2 for k, f in fits.items()}
    shares, ranked = _ranked(ssr, chosen, prob.n * noise.rms_deg**2)
    floor = sensor_floor(t, pw_q, pw_h, meas, nominal_run.theta_deg, noise, colour if coloured else 1.0)
    unexplained = _unexplained(whole, floor)
    found_terms = (discover(prob, list({final.effects: final, (): fits[()]}.values()),
                            lambda th: _parts(th, meas, prob.n_fit)) if unexplained else None)
    sig = signature(t, pw_q, meas, nominal_run, leg)
    sig_text = describe_signature(sig)
    res_sig = (signature(t, pw_q, meas, nominal_run, leg, corrected_deg=final.theta_deg)
               if unexplained and chosen else None)
    pre, pre_words = _cleaned_effects(cleaned, raw, prob, nominal_run.theta_deg, noise.rms_deg)
    effects = _found(ranked, final, shares, leg, prob.pulls_hamstrings) + pre
    remaining = (remaining_words(whole.t_s, whole.measured_deg, whole.corrected_deg, noise, leg, pw_h_all)
                 if unexplained else "")
    ambiguous = _ambiguous(singles, chosen, {k: v / prob.var_white for k, v in ssr.items()})
    explanation = (explain(ranked, final, leg, sig_text, unexplained, res_sig, remaining)
                   + (discovered_words(found_terms, _parts(final.theta_deg, meas, prob.n_fit)) if unexplained else "")
                   + _caveats(chosen, ranked, ambiguous, prob, final) + _selection_words(sel, singles, chosen)
                   + pre_words)
    top_us = pw_above_limit_us(leg, pw_q_all, pw_h_all) if recorded_pw else None
    explanation += _measurement_notes(colour if coloured else None, top_us, leg) + windowing_words(whole.windowing)
    wt = whole.t_s
    return Diagnosis(
        subject=leg.name, effect=effects[0].effect, explanation=explanation,
        windows=windows(wt, whole.measured_deg - whole.base_deg, noise), parameters=effects[0].parameters,
        fit=_figures(prob, final, whole, floor, filter_kind, filter_misfit, colour),
        candidates=_candidates(fits, nominal_run.theta_deg, meas, prob.n_fit, leg), effects=effects,
        unexplained=unexplained, discovered=found_terms, heldout_fraction=whole.heldout_fraction(prob.n_fit),
        ambiguous_with=ambiguous, signature=sig, signature_text=sig_text,
        residual_windows=windows(wt, whole.measured_deg - whole.corrected_deg, noise), noise=noise, t_s=wt,
        measured_deg=whole.measured_deg, nominal_deg=whole.nominal_deg, corrected_deg=whole.corrected_deg,
        pw_q_us=pw_q_all, pw_h_us=pw_h_all, n_fit=prob.n_fit, fcm=leg.fcm, elapsed_s=time.perf_counter() - t0,
        pw_recorded_max_us=top_us, windowing=whole.windowing, selection=sel,
    )


def _whole(leg: LegParams, recording_all: tuple, left_out: np.ndarray, prob: Problem, none_fit: Fit, final: Fit,
           nominal_deg: np.ndarray, recorded_pw: bool, progress) -> Whole:
    """The models over the whole recording (``recording_all``: time, both PW and the cleaned angle); beyond the
    analysed part by ``long.extend``. At the samples ``left_out`` of every fit the measured angle is set to the
    corrected model's: they are not judged either."""
    t_all, pw_q_all, pw_h_all, meas_all = recording_all
    n = prob.n
    whole = (Whole(t_all[:n], meas_all[:n], nominal_deg, none_fit.theta_deg, final.theta_deg) if n == t_all.size
             else extend(leg, t_all, pw_q_all, pw_h_all, meas_all, none_fit, final, prob.n_fit, n, recorded_pw,
                         progress))
    whole.measured_deg = np.where(left_out, whole.corrected_deg, whole.measured_deg)
    return whole


def _arrays(leg: LegParams, t_s, pw_q_us, pw_h_us, measured_deg):
    """The leg without its delays and sensor zero and the recording in its frame (``nominal_frame``), as float
    arrays: time, both PW (none for the hamstrings: 0), the angle as measured and as cleaned (``_clean``), the
    samples left out of every fit, and what the effects that clean found."""
    t = np.asarray(t_s, float)
    pw_h = np.zeros_like(t) if pw_h_us is None else np.asarray(pw_h_us, float)
    leg, t, pw_q, pw_h, raw = nominal_frame(leg, t, np.asarray(pw_q_us, float), pw_h, measured_deg)
    return (leg, t, pw_q, pw_h, raw, *_clean(t, raw, pw_q, pw_h, math.degrees(leg.theta0_rad)))


def _ambiguous(singles: list[str], chosen: tuple[str, ...], chi2: dict[tuple[str, ...], float]) -> list[str]:
    """The other single physics effects that fit as well as a chosen single physics effect (for a single
    effect only: in a pair, each single is a partial fit and alike ones say nothing)."""
    return [e for e in singles if len(chosen) == 1 and e not in chosen and CANDIDATES[e].kind == PHYSICS
            and CANDIDATES[chosen[0]].kind == PHYSICS and chi2[(e,)] - chi2[chosen] < AMBIGUOUS_GAIN]


def _choose(prob: Problem, t: np.ndarray, meas: np.ndarray, pw_q: np.ndarray, pw_h: np.ndarray, noise,
            nominal_heldout_ssr: float):
    """Fit every single effect, choose the answer, and judge it again against the sensor's slow noise when the
    rests show coloured noise. Returns (fits, singles best first, chosen effects, slow-noise ratio, evidence)."""
    fits: dict[tuple[str, ...], Fit] = {(): prob.finish((), {})}
    for e in prob.candidates:
        fits[(e,)] = fit_effects(prob, (e,))
    singles = sorted(prob.candidates, key=lambda e: fits[(e,)].score)
    chosen, sel = _select(prob, fits, singles, noise.rms_deg, nominal_heldout_ssr)
    colour = slow_noise_ratio(t, (meas - fits[(singles[0],)].theta_deg) * prob.counted, pw_q, pw_h, noise)
    if colour > COLOURED_RATIO and _physics(chosen):
        chosen, sel = _against_slow_noise(prob, fits, chosen, colour**2, noise.rms_deg, nominal_heldout_ssr, sel)
    return fits, singles, chosen, colour, sel


def _measurement_notes(coloured_ratio: float | None, recorded_top_us: float | None, leg: LegParams) -> str:
    """Sentences on how the recording was read: coloured sensor noise, PW taken as recorded."""
    text = ""
    if coloured_ratio is not None:
        text += (f" The rests hold {coloured_ratio:.1f}x the slow residual that white sensor noise leaves: the "
                 "sensor's noise is coloured (low-frequency), and a model is judged against it.")
    if recorded_top_us is not None:
        text += (f" Its PW reaches {recorded_top_us:g} us, above the {leg.pw_max_us:g} us safety limit: taken as "
                 "recorded (what another stimulator delivered).")
    return text
