"""force_capacity_shift of the hamstrings: their force capacity a constant factor off. Fitted only on
recordings that stimulate the hamstrings; reported as SPEC §6's force_capacity_shift, muscle hamstrings."""

from __future__ import annotations

from dataclasses import replace

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs


class HamstringsCapacityShift(Effect):
    name = "hamstrings_capacity_shift"
    null = {"fcm_factor": 1.0}
    reported_as = "force_capacity_shift"
    needs_hamstrings = True
    names = ("fcm_factor",)
    lower, upper = (0.1,), (5.0,)
    grid = ((0.2, 0.4, 0.6, 0.8, 1.25, 1.6, 2.2, 3.2),)
    benchmark_part = 1
    forms = ("fcm_and_kcm",)
    short = "hams shift"
    size_unit = "hamstrings Fcm factor"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.hamstrings(fcm_n=k.leg.hamstrings.fcm_n * p["fcm_factor"])  # Kcm follows (SPEC §3)

    def muscle(self, p, hamstrings_stimulated: bool) -> str:
        return "hamstrings"

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["fcm_n"] = p["fcm_factor"] * leg.hamstrings.fcm_n
        return p

    def words(self, fit, leg) -> str:
        s = fit.params[self.name]["fcm_factor"]
        fcm = leg.hamstrings.fcm_n
        return (f"The hamstrings are {'stronger' if s > 1 else 'weaker'} than their model throughout the session: "
                f"force capacity x{s:.2f}, Fcm about {s * fcm:.0f} N instead of {fcm:.0f} N.")

    def draw(self, rng, form: str) -> dict:
        f = rng.uniform(0.3, 0.6) if rng.random() < 0.5 else rng.uniform(1.6, 3.0)
        return {"effect": self.name, "form": form, "fcm_factor": f}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        t.h = replace(t.h, fcm_n=t.h.fcm_n * e["fcm_factor"])

    def truth_size(self, e: dict, info: dict) -> float:
        return e["fcm_factor"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["fcm_factor"]
