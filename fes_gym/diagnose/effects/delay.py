"""electromechanical_delay: force follows each quadriceps pulse later than the model says."""

from __future__ import annotations

from fes_gym.diagnose.effects.base import Effect, KernelInputs, TruthInputs

GRID_MS = 2.5  # the generator's delays are whole substeps of its 2.5 ms step (a pulse-grid delay)


def physiological_delay_ms(fit) -> float:
    """The fitted delay less what a causally applied anti-noise filter adds to it."""
    return max(fit.params[ElectromechanicalDelay.name]["delay_ms"] - 1e3 * fit.sensor_lag_s, 0.0)


class ElectromechanicalDelay(Effect):
    name = "electromechanical_delay"
    null = {"delay_ms": 0.0}
    names = ("delay_ms",)
    lower, upper = (0.0,), (300.0,)
    grid = ((15.0, 35.0, 60.0, 100.0, 150.0, 220.0),)
    absorbs_sensor_lag = True  # it fits the whole delay itself: no separate sensor lag
    forms = ("pulse_grid",)
    short = "delay"
    size_unit = "delay (ms)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        k.delay_s = p["delay_ms"] * 1e-3

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["total_delay_ms"] = p["delay_ms"]
        p["sensor_lag_ms"] = 1e3 * fit.sensor_lag_s
        p["delay_ms"] = physiological_delay_ms(fit)
        return p

    def words(self, fit, leg) -> str:
        return (f"Force follows each pulse {physiological_delay_ms(fit):.0f} ms later than the model says "
                "(electromechanical delay).")

    def draw(self, rng, form: str) -> dict:
        return {"effect": self.name, "form": form, "delay_ms": GRID_MS * round(rng.uniform(25.0, 100.0) / GRID_MS)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        t.delay_steps = round(e["delay_ms"] * 1e-3 / t.h_s)

    def truth_size(self, e: dict, info: dict) -> float:
        return e["delay_ms"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["delay_ms"]
