"""Measurement effects (SPEC §6): what the angle sensor adds, estimated and reported like the physics but
never as the physics left out. ``sensor_offset``: the sensor's zero off by a constant; ``sensor_drift``:
the zero moving at a steady rate during the recording (a slow wander, to first order).

A sensor's zero drifts whether the leg moves or not. So a drift fitted over the whole recording must also hold
where the leg is known to rest, before the first pulse (``rest_offset.opening_rest``, when at least
``rest_offset.MIN_REST_S`` long): a drift that leaves there more than ``REST_WORSENING`` times the squared
residual of the model without it is contradicted by the recording itself (it stands in for the model's error
while the muscles pull) and is never named."""

from __future__ import annotations

import numpy as np

from fes_gym.diagnose.effects.base import MEASUREMENT, Effect, KernelInputs, TruthInputs, residual_ratio
from fes_gym.diagnose.effects.rest_offset import MIN_REST_S, opening_rest

# plausible value: a drift the opening rest shows lowers its residual there, one it contradicts raises it
REST_WORSENING = 2.0


class _Sensor(Effect):
    kind = MEASUREMENT
    benchmark_part = 1

    def muscle(self, p, hamstrings_stimulated: bool) -> None:
        return None


class SensorOffset(_Sensor):
    name = "sensor_offset"
    null = {"offset_deg": 0.0}
    names = ("offset_deg",)
    lower, upper = (-30.0,), (30.0,)
    grid = ((-8.0, -4.0, -1.5, 1.5, 4.0, 8.0),)
    forms = ("constant",)
    short = "offset"
    size_unit = "offset (deg)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        offset = p["offset_deg"]
        k.sensor_deg.append(lambda t_s: offset)

    def words(self, fit, leg) -> str:
        return (f"The angle sensor's zero is off by {fit.params[self.name]['offset_deg']:+.1f} deg (a measurement "
                "effect, not physics: re-zero the sensor with the leg at rest).")

    def draw(self, rng, form: str) -> dict:
        return {"effect": self.name, "form": form, "offset_deg": rng.uniform(1.5, 5.0) * rng.choice((-1.0, 1.0))}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        t.sensor_deg.append(lambda t_s, rng: np.full(t_s.size, e["offset_deg"]))

    def truth_size(self, e: dict, info: dict) -> float:
        return e["offset_deg"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["offset_deg"]


class SensorDrift(_Sensor):
    name = "sensor_drift"
    null = {"drift_deg_per_min": 0.0, "bend_deg_per_min2": 0.0}
    names = ("zero_start_deg", "drift_deg_per_min", "bend_deg_per_min2")  # a slow wander to second order
    lower, upper = (-30.0, -30.0, -30.0), (30.0, 30.0, 30.0)
    grid = ((-2.0, 0.0, 2.0), (-4.0, -1.5, 1.5, 4.0), (0.0,))
    forms = ("linear", "wander")
    short = "drift"
    size_unit = "zero change over the recording (deg)"

    def apply(self, k: KernelInputs, p: dict[str, float]) -> None:
        start, rate, bend = p["zero_start_deg"], p["drift_deg_per_min"], p.get("bend_deg_per_min2", 0.0)
        k.sensor_deg.append(lambda t_s: start + ((t_s - t_s[0]) / 60.0) * (rate + bend * (t_s - t_s[0]) / 60.0))

    @staticmethod
    def _range_deg(p: dict[str, float], duration_s: float) -> float:
        """How far the zero moves over the recording (its largest minus its smallest value)."""
        m = np.linspace(0.0, duration_s / 60.0, 201)
        zero = m * (p["drift_deg_per_min"] + p.get("bend_deg_per_min2", 0.0) * m)
        return float(np.ptp(zero))

    def unsupported(self, fit, none_fit, prob) -> dict[str, str]:
        rest = opening_rest(prob.t, prob.pw_q_us, prob.pw_h_us)
        t = prob.t[rest]
        if t.size < 2 or t[-1] - t[0] < MIN_REST_S:
            return {}
        ratio = residual_ratio(fit, none_fit, prob, rest)
        if ratio <= REST_WORSENING:
            return {}
        return {"drift_deg_per_min": f"the {t[-1] - t[0]:.0f} s rest before the first pulse contradicts it: the "
                                     f"drift leaves there {ratio:.3g}x the squared residual of the model without it"}

    def report(self, fit, leg) -> dict[str, float]:
        p = dict(fit.params[self.name])
        p["drift_range_deg"] = self._range_deg(p, fit.duration_s)
        return p

    def words(self, fit, leg) -> str:
        p = fit.params[self.name]
        return (f"The angle sensor's zero moves by {self._range_deg(p, fit.duration_s):.1f} deg over the recording "
                f"({p['drift_deg_per_min']:+.1f} deg per minute at first, from {p['zero_start_deg']:+.1f} deg; a "
                "measurement effect, not physics).")

    def draw(self, rng, form: str) -> dict:
        if form == "linear":
            rate = rng.uniform(1.5, 4.0) * rng.choice((-1.0, 1.0))
            return {"effect": self.name, "form": form, "drift_deg_per_min": rate}
        return {"effect": self.name, "form": form, "amplitude_deg": rng.uniform(1.5, 3.0),
                "period_s": rng.uniform(120.0, 300.0), "phase_rad": rng.uniform(0.0, 2 * np.pi)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        if e["form"] == "linear":
            t.sensor_deg.append(lambda t_s, rng: e["drift_deg_per_min"] / 60.0 * t_s)
        else:  # a slow wander: one sinusoid longer than the recording, not a straight line
            t.sensor_deg.append(lambda t_s, rng: e["amplitude_deg"] * (
                np.sin(2 * np.pi * t_s / e["period_s"] + e["phase_rad"]) - np.sin(e["phase_rad"])))

    def truth_size(self, e: dict, info: dict) -> float:
        return info["sensor_range_deg"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["drift_range_deg"]
