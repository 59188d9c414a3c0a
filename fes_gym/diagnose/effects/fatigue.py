"""fatigue and potentiation: the quadriceps' force capacity falls (rises) with the stimulation delivered.

Both act on SPEC §2's fitness state, so they are never fitted together (``EXCLUSIVE``).
"""

from __future__ import annotations

import math

import numpy as np

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs
from fes_gym.model import FatigueParams

NO_RECOVERY_PER_S = 1e-3  # a fatigue recovery slower than 1/1000 s is none within a session
MIN_CURVATURE = 1e-9  # c = 0 runs as 1e-9: the loss rate is then r0 (1 - 1e-9 (1 - mu)), linear to 1e-9


def spec_fatigue(loss_rate_per_s: float, curvature: float) -> tuple[float, float]:
    """SPEC's (mu_min, T_fat) for a loss rate r0 and curvature c: mu_min = 1 - 1/c, T_fat = 1 / (c r0), so that
    (mu_min - mu) / T_fat = -r0 (1 - c (1 - mu)); c = 0 (a linear loss) as a floor far below 0, never reached."""
    c = max(curvature, MIN_CURVATURE)
    return 1.0 - 1.0 / c, 1.0 / (c * max(loss_rate_per_s, 1e-12))


class _Capacity(Effect):
    """Shared by fatigue and potentiation: sized by the capacity change at the end of the recording."""

    def report(self, fit, leg) -> dict[str, float]:
        return dict(fit.params[self.name]) | {"capacity_end_pct": 100.0 * float(fit.mu_q[-1])}

    def truth_size(self, e: dict, info: dict) -> float:
        return abs(100.0 * info["capacity_end"] - 100.0)  # capacity lost or gained by the end, %

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return abs(p["capacity_end_pct"] - 100.0)


class Fatigue(_Capacity):
    """SPEC's fitness, mu' = -r0 (1 - c (1 - mu)) a + (1 - mu)(1 - a) rec: r0 the share of capacity lost per
    s of full activation at first, c the curvature (0: a straight, linear loss; 1: toward a floor at 0;
    c > 1: toward the floor 1 - 1/c, SPEC's mu_min, with T_fat = 1 / (c r0)); a recovery rate that may be
    0; hamstrings fatigue too (1) or not (0). Below c = 1 (no floor reached) and above (a floor) are two
    families of forms, and the fit is started in each (always: it is cheap)."""

    name = "fatigue"
    null = {"loss_rate_per_s": 0.0}
    names = ("loss_rate_per_s", "curvature", "recovery_per_s")
    lower, upper = (0.0, 0.0, 0.0), (0.3, 10.0, 0.2)
    grid = ((0.003, 0.008, 0.02, 0.05, 0.12), (0.0, 2.0), (0.02, 0.001))
    choice = "hamstrings"
    shape, shape_split, shape_start_ratio = "curvature", 1.0, math.inf
    forms = ("spec", "no_recovery", "linear")
    short = "fatigue"
    size_unit = "capacity lost by the end (%)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.fatigue = FatigueParams(*spec_fatigue(p["loss_rate_per_s"], p["curvature"]),
                                  t_rec_s=1.0 / max(p["recovery_per_s"], 1e-12))
        k.hamstrings_fatigue = p.get("hamstrings", 1.0) != 0.0

    def muscle(self, p: dict[str, float], hamstrings_stimulated: bool) -> str:
        return "both" if hamstrings_stimulated and p.get("hamstrings", 1.0) != 0.0 else "quadriceps"

    def report(self, fit, leg) -> dict[str, float]:
        p = super().report(fit, leg)
        if p["recovery_per_s"] > NO_RECOVERY_PER_S:
            p["t_rec_s"] = 1.0 / p["recovery_per_s"]
        if p["curvature"] > 1.0:  # a floor above 0: SPEC's own (mu_min, T_fat)
            p["mu_min"], p["t_fat_s"] = spec_fatigue(p["loss_rate_per_s"], p["curvature"])
        return p

    def words(self, fit, leg) -> str:
        p = fit.params[self.name]
        r0, c = 100.0 * p["loss_rate_per_s"], p["curvature"]
        per_s = f"{r0:.1f} % of its force per s of full stimulation (all fibres recruited)"
        if c > 1.0:
            mu_min, t_fat = spec_fatigue(p["loss_rate_per_s"], c)
            shape = (f"At first it loses {per_s}, slowing toward a floor of {100 * mu_min:.0f} % (fatigue time "
                     f"constant {t_fat:.0f} s of stimulation)")
        elif c < 0.1:
            shape = f"It loses {per_s} at a steady rate, no floor reached (a linear loss)"
        else:
            shape = (f"At first it loses {per_s}, a little less as it falls, no floor reached (curvature {c:.2f}: "
                     "0 is a linear loss, 1 a loss toward 0)")
        rate = p["recovery_per_s"]
        rec = f"recovery time constant {1 / rate:.0f} s" if rate > NO_RECOVERY_PER_S else "no recovery in the rests"
        who = " (the hamstrings do not fatigue)" if p.get("hamstrings", 1.0) == 0.0 else ""
        return (f"The quadriceps fatigues{who}: its force capacity falls with the stimulation delivered, to "
                f"{100 * fit.mu_q[-1]:.0f} % of the initial value by the end. {shape}; {rec}.")

    def draw(self, rng, form: str) -> dict:
        u = rng.uniform
        if form == "spec":
            return {"effect": self.name, "form": form, "t_fat_s": u(25.0, 60.0), "mu_min": u(0.2, 0.5),
                    "t_rec_s": u(40.0, 80.0)}
        if form == "no_recovery":
            return {"effect": self.name, "form": form, "tau_activation_s": u(10.0, 30.0), "mu_min": u(0.3, 0.6)}
        return {"effect": self.name, "form": form, "loss_per_activation_s": u(0.012, 0.03)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        if e["form"] == "spec":
            t.fatigue = FatigueParams(mu_min=e["mu_min"], t_fat_s=e["t_fat_s"], t_rec_s=e["t_rec_s"])
        elif e["form"] == "no_recovery":
            t.gains *= e["mu_min"] + (1 - e["mu_min"]) * np.exp(-t.cum_activation_s / e["tau_activation_s"])
        else:
            t.gains *= np.maximum(0.2, 1.0 - e["loss_per_activation_s"] * t.cum_activation_s)


class Potentiation(_Capacity):
    """SPEC's fitness equation with a ceiling above 1: capacity climbs while stimulated, decays at rest."""

    name = "potentiation"
    null = {"mu_max": 1.0}
    open_upper = ("t_pot_s", "t_rec_s")  # a rise or a recovery slower than the recording shows
    names = ("t_pot_s", "mu_max", "t_rec_s")
    lower, upper = (3.0, 1.02, 5.0), (900.0, 4.0, 5000.0)
    grid = ((10.0, 25.0, 60.0, 150.0, 400.0), (1.3, 2.0), (50.0, 1000.0))
    forms = ("spec_ceiling", "staircase")
    short = "potent"
    size_unit = "capacity gained by the end (%)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.fatigue = FatigueParams(mu_min=p["mu_max"], t_fat_s=p["t_pot_s"], t_rec_s=p["t_rec_s"])

    def words(self, fit, leg) -> str:
        p = fit.params[self.name]
        return (f"The quadriceps potentiates: its force capacity rises with the stimulation delivered, to "
                f"{100 * fit.mu_q[-1]:.0f} % of the initial value by the end (time constant {p['t_pot_s']:.0f} s, "
                f"ceiling {100 * p['mu_max']:.0f} %).")

    def draw(self, rng, form: str) -> dict:
        if form == "spec_ceiling":
            return {"effect": self.name, "form": form, "t_pot_s": rng.uniform(30.0, 80.0),
                    "mu_max": rng.uniform(1.4, 1.9)}
        return {"effect": self.name, "form": form, "tau_activation_s": rng.uniform(3.0, 10.0),
                "gain": rng.uniform(0.15, 0.4)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        if e["form"] == "spec_ceiling":
            t.fatigue = FatigueParams(mu_min=e["mu_max"], t_fat_s=e["t_pot_s"], t_rec_s=50.0)
        else:
            t.gains *= 1.0 + e["gain"] * (1.0 - np.exp(-t.cum_activation_s / e["tau_activation_s"]))
