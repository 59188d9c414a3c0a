"""What ``identify`` returns (``IdentifyResult``) and the error it raises."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fes_gym.identify.legs import as_recording, model_angle
from fes_gym.io import (
    Protocol,
    recording_currents,
)
from fes_gym.model import LegParams
from fes_gym.model.muscles import muscle_model_of


class IdentifyError(ValueError):
    """Recordings or a template that cannot be identified from; the message is one line."""


@dataclass
class IdentifyResult:
    """What ``identify`` found, in the style of ``scipy.optimize.OptimizeResult``.

    leg: the identified leg at the reference currents (``reference_current_ma``), loadable everywhere.
    values: every parameter of ``PARAMETERS`` (unit in ``units``), free or held.
    ci95: name -> (lo, hi), the 95 % interval of each free parameter (held ones: absent).
    fixed: name -> why, for every parameter held (the inertia, unstimulated muscles, unpinned values).
    correlations: (a, b, r) for the free parameters whose estimates correlate above |0.8|.
    nrmsd_pct: Eq. 19 over all recordings (root mean square of the per-recording values, each over its measured range);
    per_recording_nrmsd_pct: name -> Eq. 19 of each recording, over its measured samples (``measured_samples``).
    noise_floor_deg: the sensor noise measured on the recordings' rests, its colour included (``measured_at_rest``;
        the second-difference white-noise estimate, ``noise_floor_white_deg``, where no recording rests).
    rest_rms_deg: RMS of the angle about its median before the first pulse (the sensor's slow wander at rest
        included, which a white-noise estimate misses; None when no recording rests 0.5 s first).
    sensor_offset_deg: measured = model + offset (the sensor's zero; a measurement effect, not physics).
    reference_current_ma: muscle -> current the leg's recruitment curve refers to (None: not recorded).
    model_deg: per recording, the identified model's angle as the sensor would read it (offset added).
    autocorrelation_factor: the residual's integrated autocorrelation time (samples), by which variances were inflated.
    rounds: per fit run (one more each time a parameter had to be held): free parameters, NRMSD, the one held after.
    warnings: sentences for the user (a held value that binds the fit); nfev: simulations in all.
    """

    leg: LegParams
    values: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    fixed: dict[str, str]
    units: dict[str, str]
    correlations: list[tuple[str, str, float]]
    nrmsd_pct: float
    per_recording_nrmsd_pct: dict[str, float]
    noise_floor_deg: float
    rest_rms_deg: float | None
    sensor_offset_deg: float
    reference_current_ma: dict[str, float | None]
    model_deg: list[np.ndarray]
    recordings: list[str]
    template: str
    autocorrelation_factor: float = 1.0
    rounds: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    nfev: int = 0
    success: bool = True
    message: str = ""
    extra: dict = field(default_factory=dict)

    def simulate(self, recording: Protocol | str | Path) -> np.ndarray:
        """The identified model's angle (deg, as the sensor reads it) for any recording: its currents move
        the recruitment curves, the delays and the sensor offset apply (``model_deg`` holds it for the fitted ones)."""
        return model_angle(self.leg, self.values, as_recording(recording), self.reference_current_ma)

    def leg_for(self, recording: Protocol | str | Path) -> LegParams:
        """The identified leg at a recording's currents (one per muscle; a current that changes within the
        recording is ``simulate``'s ``currents_ma`` per sample)."""
        return self.leg.at_currents(recording_currents(as_recording(recording)))

    def to_json(self) -> dict:
        """The SPEC 7 ``identify.json`` content."""
        params = {}
        for name, value in self.values.items():
            ci = self.ci95.get(name)
            params[name] = {"value": value, "unit": self.units[name], "ci95": list(ci) if ci else None,
                            "fixed": name in self.fixed, "why": self.fixed.get(name, "")}
        return {
            "recordings": self.recordings,
            "template": self.template,
            "muscle_model": muscle_model_of(self.leg).name,
            "parameters": params,
            "correlations": [[a, b, round(r, 3)] for a, b, r in self.correlations],
            "fit": {"nrmsd_pct": self.nrmsd_pct, "per_recording": self.per_recording_nrmsd_pct,
                    "noise_floor_deg": self.noise_floor_deg, "rest_rms_deg": self.rest_rms_deg,
                    **self.extra.get("noise", {})},
            "measurement": {"sensor_offset_deg": self.sensor_offset_deg},
            "reference_current_ma": self.reference_current_ma,
            "pw_scale_us": self.leg.pw_scale_us,
            "autocorrelation_factor": self.autocorrelation_factor,
            "rounds": self.rounds,
            "warnings": self.warnings,
            "nfev": self.nfev,
            "free_swings": self.extra.get("free_swings", []),
            "free_swings_amplitude_trend": self.extra.get("free_swings_amplitude_trend"),
            # recordings longer than the diagnosis reads whole, fitted on their first part (s from the start)
            "analysed_s": self.extra.get("analysed_s", {}),
        }
