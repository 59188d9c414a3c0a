"""passive_stiffness: passive joint torque that grows nonlinearly toward the ends of the range."""

from __future__ import annotations

import math

import numpy as np

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs
from fes_gym.model.passive import (
    PASSIVE_CUBIC,
    PASSIVE_EXP,
    PASSIVE_MIX,
    PASSIVE_REF_RAD,
    PASSIVE_SINH,
    passive_flex_torque,
)

FORM_IDS = {"exponential": PASSIVE_EXP, "sinh": PASSIVE_SINH, "cubic": PASSIVE_CUBIC}


class PassiveStiffness(Effect):
    """shape: a symmetric cubic (-1, no linear part at rest, width unused), symmetric sinh (0) or acting
    toward full extension only (1: exponential), mixed in between."""

    name = "passive_stiffness"
    null = {"torque_at_60deg_nm": 0.0}
    names = ("torque_at_60deg_nm", "width_rad", "shape")
    lower, upper = (0.0, 0.12, -1.0), (25.0, 2.0, 1.0)
    grid = ((0.5, 1.5, 3.0, 6.0, 12.0), (0.25, 0.6), (-1.0, 0.0, 1.0))
    shape = "shape"
    forms = ("exponential", "sinh", "cubic")
    short = "passive"
    size_unit = "passive torque at max extension (N m)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.passive = np.array([PASSIVE_MIX, p["torque_at_60deg_nm"], p["width_rad"], p.get("shape", 0.0)])

    def muscle(self, p, hamstrings_stimulated: bool) -> None:
        return None

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["width_deg"] = math.degrees(p["width_rad"])
        return p

    def words(self, fit, leg) -> str:
        p = fit.params[self.name]
        side = p.get("shape", 0.0)
        where = ("acting mostly toward full extension" if side > 0.75 else
                 "stronger toward full extension than toward flexion" if side >= 0.25 else "symmetric about rest")
        shape = ("cubic in the angle from rest" if side < -0.75 else
                 f"shape width {math.degrees(p['width_rad']):.0f} deg" + (", partly cubic" if side < -0.25 else ""))
        return (f"A passive joint torque beyond gravity resists movement away from rest, growing steeply toward "
                f"the ends of the range: {p['torque_at_60deg_nm']:.1f} N m at 60 deg of extension from rest "
                f"({shape}, {where}).")

    def draw(self, rng, form: str) -> dict:
        w = rng.uniform(0.2, 0.45) if form == "exponential" else rng.uniform(0.3, 0.8)
        return {"effect": self.name, "form": form, "torque_at_60deg_nm": rng.uniform(1.5, 5.0), "width_rad": w}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        t.passive = np.array([FORM_IDS[e["form"]], e["torque_at_60deg_nm"], e["width_rad"]])
        if e["form"] == "exponential":  # size is quoted at 60 deg: rescale the exponential's amplitude
            t.passive[1] /= 1.0 - math.exp(-PASSIVE_REF_RAD / e["width_rad"])

    def truth_size(self, e: dict, info: dict) -> float:
        return info["passive_at_max_ext_nm"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        pas = np.array([PASSIVE_MIX, p["torque_at_60deg_nm"], p["width_rad"], p.get("shape", 0.0)])
        return float(passive_flex_torque(math.radians(min_angle_deg), leg.to_array(), pas))
