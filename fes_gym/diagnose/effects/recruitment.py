"""recruitment_shift: the quadriceps' PW -> recruitment curve has moved (e.g. an electrode moved)."""

from __future__ import annotations

from dataclasses import replace

from fes_gym.diagnose.effects.base import Effect, KernelInputs


class RecruitmentShift(Effect):
    name = "recruitment_shift"
    null = {"threshold_shift_us": 0.0, "slope_factor": 1.0}
    # the threshold moves; the slope of the curve (c2) may change with it
    names = ("threshold_shift_us", "slope_factor")
    lower, upper = (-150.0, 0.4), (150.0, 2.5)
    grid = ((-120.0, -80.0, -45.0, -20.0, 20.0, 45.0, 80.0, 120.0), (1.0,))
    forms = ("threshold", "threshold_and_slope")
    short = "recruit"
    size_unit = "threshold shift (us)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        q = k.leg.quadriceps
        k.quadriceps(c3=q.c3 + p["threshold_shift_us"] / k.leg.pw_scale_us, c2=q.c2 * p.get("slope_factor", 1.0))

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["c3"] = leg.quadriceps.c3 + p["threshold_shift_us"] / leg.pw_scale_us
        p["c2"] = leg.quadriceps.c2 * p["slope_factor"]
        return p

    def words(self, fit, leg) -> str:
        p = fit.params[self.name]
        d = p["threshold_shift_us"]
        c3_us = leg.quadriceps.c3 * leg.pw_scale_us
        slope = p.get("slope_factor", 1.0)
        steep = "" if abs(slope - 1) < 0.05 else f", its slope x{slope:.2f} ({'steeper' if slope > 1 else 'flatter'})"
        return (f"The PW-to-recruitment curve has moved by {d:+.0f} us (half recruitment at {c3_us + d:.0f} us "
                f"instead of {c3_us:.0f} us{steep}), as after an electrode shift: the same PW recruits "
                f"{'fewer' if d > 0 else 'more'} fibres.")

    def draw(self, rng, form: str) -> dict:
        d = rng.uniform(25.0, 70.0) * (1 if rng.random() < 0.5 else -1)
        return {"effect": self.name, "form": form, "threshold_shift_us": d,
                "slope_factor": rng.uniform(0.75, 1.3) if form == "threshold_and_slope" else 1.0}

    def truth_curve(self, q, e: dict, leg):
        return replace(q, c3=q.c3 + e["threshold_shift_us"] / leg.pw_scale_us, c2=q.c2 * e["slope_factor"])

    def truth(self, t, e: dict, leg) -> None:
        pass  # the curve moved in ``truth_curve``, before the activation is summed

    def truth_size(self, e: dict, info: dict) -> float:
        return e["threshold_shift_us"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["threshold_shift_us"]
