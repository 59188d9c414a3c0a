"""The residual's signature: numbers that describe how a recording departs from a model, and those
numbers in words."""

from __future__ import annotations

import math

import numpy as np

from fes_gym.diagnose.signals import lowpass
from fes_gym.model import LegParams

SIG_STEP = 0.025  # a change of the measured/model extension ratio worth putting into words
NO_PATTERN = "No clear pattern: the residual looks like noise."


def signature(t_s, pw_q_us, measured_deg, nominal_run, leg: LegParams, corrected_deg=None) -> dict:
    """Numbers that describe the residual: strength ratio, its trend with delivered stimulation, its
    dependence on angle and PW, and the lag that best aligns model and measurement."""
    model = nominal_run.theta_deg if corrected_deg is None else np.asarray(corrected_deg)
    theta0 = math.degrees(leg.theta0_rad)
    ext_model = theta0 - model
    ext_meas = theta0 - measured_deg
    fs = (t_s.size - 1) / (t_s[-1] - t_s[0])
    active = ext_model > max(5.0, 0.15 * ext_model.max())
    out: dict = {"active_fraction": round(float(active.mean()), 3)}
    if active.sum() < 20:
        return out
    ratio = lowpass(ext_meas, fs) [active] / ext_model[active]
    out["extension_ratio"] = round(float(np.median(ratio)), 3)
    cum = np.cumsum(nominal_run.alpha_q) / fs  # delivered stimulation, recruitment x seconds
    c = cum[active]
    third = np.quantile(c, [1 / 3, 2 / 3])
    out["ratio_early"] = round(float(np.median(ratio[c <= third[0]])), 3)
    out["ratio_late"] = round(float(np.median(ratio[c >= third[1]])), 3)
    e = ext_model[active]
    hi_e = e >= np.quantile(e, 0.75)
    out["ratio_most_extended"] = round(float(np.median(ratio[hi_e])), 3)
    out["ratio_least_extended"] = round(float(np.median(ratio[e <= np.quantile(e, 0.4)])), 3)
    pw = pw_q_us[active]
    lo_pw, hi_pw = pw < np.quantile(pw, 0.35), pw > np.quantile(pw, 0.65)
    if lo_pw.sum() > 10 and hi_pw.sum() > 10 and np.quantile(pw, 0.65) - np.quantile(pw, 0.35) > 20:
        out["ratio_low_pw"] = round(float(np.median(ratio[lo_pw])), 3)
        out["ratio_high_pw"] = round(float(np.median(ratio[hi_pw])), 3)
    r = measured_deg - model
    fq = nominal_run.fq_n
    if np.std(fq) > 0 and np.std(r) > 0:
        out["force_correlation"] = round(float(np.corrcoef(lowpass(r, fs), fq)[0, 1]), 3)
    dth = np.gradient(model, t_s)
    lag = -float(r @ dth / (dth @ dth))  # r ~ -lag * theta' for a small time shift
    out["lag_ms"] = round(1e3 * lag, 1)
    den = float(r @ r)
    shifted = r + lag * dth
    out["lag_explains_pct"] = round(100.0 * (1.0 - float(shifted @ shifted) / den), 1) if den > 0 else 0.0
    return out


def describe_signature(sig: dict) -> str:
    """The signature in words."""
    if "extension_ratio" not in sig:
        return "The leg barely moved, so the residual has no usable signature."
    words = []
    ratio = sig["extension_ratio"]
    if abs(ratio - 1) > 0.03:
        words.append(f"the leg extends {abs(ratio - 1) * 100:.0f} % {'more' if ratio > 1 else 'less'} than predicted")
    if abs(sig.get("force_correlation", 0.0)) > 0.8:
        words.append("the gap scales with the predicted quadriceps force "
                     f"(correlation {sig['force_correlation']:+.2f})")
    d = sig["ratio_late"] - sig["ratio_early"]
    if abs(d) > SIG_STEP:
        words.append(f"the gap {'grows' if (d < 0) == (ratio < 1) else 'shrinks'} with the stimulation delivered "
                     f"(ratio {sig['ratio_early']:.2f} early, {sig['ratio_late']:.2f} late)")
    da = sig["ratio_most_extended"] - sig["ratio_least_extended"]
    if abs(da) > SIG_STEP:
        words.append(f"it depends on angle (ratio {sig['ratio_least_extended']:.2f} near rest, "
                     f"{sig['ratio_most_extended']:.2f} at the largest extensions)")
    if "ratio_low_pw" in sig and abs(sig["ratio_high_pw"] - sig["ratio_low_pw"]) > SIG_STEP:
        words.append(f"it depends on PW level (ratio {sig['ratio_low_pw']:.2f} at low PW, "
                     f"{sig['ratio_high_pw']:.2f} at high PW)")
    if sig["lag_explains_pct"] > 50 and abs(sig["lag_ms"]) > 5:
        words.append(f"the measurement {'lags' if sig['lag_ms'] > 0 else 'leads'} the model by about "
                     f"{abs(sig['lag_ms']):.0f} ms ({sig['lag_explains_pct']:.0f} % of the residual is a time shift)")
    if not words:
        return NO_PATTERN
    return "Signature: " + "; ".join(words) + "."
