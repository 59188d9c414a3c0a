"""What the diagnosis returns: small dataclasses, and SPEC §6's JSON made from them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from fes_gym.diagnose.signals import NoiseFloor

if TYPE_CHECKING:
    from fes_gym.diagnose.discover import Discovered

EffectSet = dict[str, dict[str, float]]  # effect name -> its parameters, e.g. {"fatigue": {"curvature": 1.4, ...}}


@dataclass
class Fit:
    """One candidate model fitted to the recording."""

    effects: tuple[str, ...]
    params: EffectSet
    theta_deg: np.ndarray
    mu_q: np.ndarray
    ssr_fit_deg2: float
    ssr_heldout_deg2: float
    score: float = 0.0  # BIC on the fitted part + chi^2 on the held-out part (lower is better)
    n_eval: int = 0
    lag_s: float = 0.0  # measurement (sensor) lag fitted with this model
    sensor_lag_s: float = 0.0  # the filter's own lag as read from the noise: not part of an electromechanical delay
    duration_s: float = 0.0  # of the recording

    @property
    def ssr_deg2(self) -> float:
        """Squared residual over the whole recording, fitted and held-out parts."""
        return self.ssr_fit_deg2 + self.ssr_heldout_deg2


@dataclass
class FoundEffect:
    """One entry of SPEC §6's ``effects``: the effect, its reported parameters, the share of the mismatch
    it explains, the muscle it concerns (None for joint and measurement effects), and its kind."""

    effect: str
    parameters: dict[str, float]
    explained_pct: float
    muscle: str | None = None
    kind: str = "physics"

    def to_json(self) -> dict:
        out = {"effect": self.effect, "parameters": self.parameters, "explained_pct": self.explained_pct}
        if self.muscle:
            out["muscle"] = self.muscle
        if self.kind != "physics":
            out["kind"] = self.kind
        return out


@dataclass
class CandidateFit:
    """One model tried: its score (criterion gain over ``none``), held-out and fitted NRMSD (%), parameters."""

    effect: str
    score: float
    nrmsd_pct: float
    fit_nrmsd_pct: float
    parameters: dict[str, dict[str, float]]

    def to_json(self) -> dict:
        return {"effect": self.effect, "score": self.score, "nrmsd_pct": self.nrmsd_pct,
                "fit_nrmsd_pct": self.fit_nrmsd_pct, "parameters": self.parameters}


@dataclass
class Diagnosis:
    """The SPEC §6 answer plus the evidence behind it (arrays for the figure)."""

    subject: str
    effect: str
    explanation: str
    windows: list[list[float]]
    parameters: dict[str, float]
    fit: dict[str, float]
    candidates: list[CandidateFit]
    effects: list[FoundEffect]
    unexplained: bool
    heldout_fraction: float
    discovered: Discovered | None = None  # the missing torque's terms, when ``unexplained``
    ambiguous_with: list[str] = field(default_factory=list)
    signature: dict = field(default_factory=dict)
    signature_text: str = ""
    residual_windows: list[list[float]] = field(default_factory=list)
    noise: NoiseFloor | None = None
    t_s: np.ndarray | None = None
    measured_deg: np.ndarray | None = None
    nominal_deg: np.ndarray | None = None
    corrected_deg: np.ndarray | None = None
    pw_q_us: np.ndarray | None = None
    pw_h_us: np.ndarray | None = None
    n_fit: int = 0
    fcm: str = ""
    elapsed_s: float = 0.0
    pw_recorded_max_us: float | None = None  # a recording's PW above PW_max, taken as recorded (SPEC §1)
    windowing: dict | None = None  # how a long recording was analysed (``long.Whole.windowing``); None: whole

    def to_json(self) -> dict:
        return {
            "subject": self.subject,
            "effect": self.effect,
            "explanation": self.explanation,
            "windows": self.windows,
            "parameters": self.parameters,
            "fit": self.fit,
            "candidates": [c.to_json() for c in self.candidates],
            "effects": [e.to_json() for e in self.effects],
            "unexplained": self.unexplained,
            **({"discovered": self.discovered.to_json()} if self.discovered else {}),
            "ambiguous_with": self.ambiguous_with,
            "signature": {"text": self.signature_text, **self.signature},
            "residual_windows": self.residual_windows,
            "model": {"fcm": self.fcm, "heldout_fraction": self.heldout_fraction,
                      "heldout_from_s": round(float(self.t_s[self.n_fit]), 3),
                      "pw_taken_as_recorded_up_to_us": self.pw_recorded_max_us,
                      **({"long_recording": self.windowing} if self.windowing else {})},
            "elapsed_s": round(self.elapsed_s, 2),
        }
