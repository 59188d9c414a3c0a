"""force_capacity_shift: the quadriceps' force capacity a constant factor off (the seed's Fcm update)."""

from __future__ import annotations

from dataclasses import replace

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs


class ForceCapacityShift(Effect):
    name = "force_capacity_shift"
    null = {"fcm_factor": 1.0, "kcm_ratio": 1.0}
    names = ("fcm_factor", "kcm_ratio")
    lower, upper = (0.2, 0.25), (5.0, 4.0)
    grid = ((0.3, 0.5, 0.7, 0.85, 1.15, 1.4, 2.0, 3.0, 4.0), (1.0,))
    forms = ("fcm_and_kcm", "fcm_only")
    short = "shift"
    size_unit = "Fcm factor"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        q = k.leg.quadriceps
        # Kcm follows Fcm (SPEC §3: Kcm = 10 Fcm / Lc0) unless kcm_ratio says the stiffness moved otherwise
        k.quadriceps(fcm_n=q.fcm_n * p["fcm_factor"], kcm_per_fcm=q.kcm_per_fcm * p.get("kcm_ratio", 1.0))

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["fcm_n"] = p["fcm_factor"] * leg.quadriceps.fcm_n
        return p

    def words(self, fit, leg) -> str:
        p = fit.params[self.name]
        fcm = leg.quadriceps.fcm_n
        s = p["fcm_factor"]
        k = p.get("kcm_ratio", 1.0)
        stiff = "" if abs(k - 1) < 0.1 else f" (its stiffness capacity Kcm x{s * k:.2f}, not in proportion)"
        return (f"The quadriceps is {'stronger' if s > 1 else 'weaker'} than its model throughout the session: "
                f"force capacity x{s:.2f}, Fcm about {s * fcm:.0f} N instead of {fcm:.0f} N{stiff}.")

    def draw(self, rng, form: str) -> dict:
        f = rng.uniform(0.35, 0.8) if rng.random() < 0.5 else rng.uniform(1.25, 3.0)  # seed Table 2: x0.33 ... x3.2
        return {"effect": self.name, "form": form, "fcm_factor": f}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        if e["form"] == "fcm_and_kcm":
            t.q = replace(t.q, fcm_n=t.q.fcm_n * e["fcm_factor"])
        else:
            t.fcm_only = e["fcm_factor"]

    def truth_size(self, e: dict, info: dict) -> float:
        return e["fcm_factor"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["fcm_factor"]
