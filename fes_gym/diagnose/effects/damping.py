"""joint_damping: the joint's viscous torque (B theta') differs from the model's."""

from __future__ import annotations

from dataclasses import replace

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs


class JointDamping(Effect):
    """B times a factor: the leg's own viscosity parameter, so the kernel needs nothing new."""

    name = "joint_damping"
    null = {"viscosity_factor": 1.0}
    names = ("viscosity_factor",)
    lower, upper = (0.05, ), (12.0,)
    grid = ((0.2, 0.4, 0.7, 1.5, 2.5, 4.0, 7.0),)
    benchmark_part = 1
    forms = ("viscous",)
    short = "damping"
    size_unit = "viscosity factor"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.leg = replace(k.leg, viscosity_nms=k.leg.viscosity_nms * p["viscosity_factor"])

    def muscle(self, p, hamstrings_stimulated: bool) -> None:
        return None

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["viscosity_nms"] = p["viscosity_factor"] * leg.viscosity_nms
        return p

    def words(self, fit, leg) -> str:
        f = fit.params[self.name]["viscosity_factor"]
        return (f"The joint is {'more' if f > 1 else 'less'} damped than its model: viscosity B x{f:.2f}, about "
                f"{f * leg.viscosity_nms:.2f} N m s/rad instead of {leg.viscosity_nms:.2f}.")

    def draw(self, rng, form: str) -> dict:
        f = rng.uniform(2.0, 5.0) if rng.random() < 0.5 else rng.uniform(0.25, 0.5)
        return {"effect": self.name, "form": form, "viscosity_factor": f}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        t.viscosity_factor *= e["viscosity_factor"]

    def truth_size(self, e: dict, info: dict) -> float:
        return e["viscosity_factor"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["viscosity_factor"]
