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
    # stimulation delivered to the quadriceps over the recording (s of full recruitment, on the curve as the
    # effects leave it: ``models.delivered_activation_s``)
    delivered_s: float = 0.0
    # effect -> parameter -> its 95 % interval (from the fit's Jacobian; absent: not from a least-squares fit)
    intervals: dict[str, dict[str, tuple[float, float]]] = field(default_factory=dict)

    @property
    def ssr_deg2(self) -> float:
        """Squared residual over the whole recording, fitted and held-out parts."""
        return self.ssr_fit_deg2 + self.ssr_heldout_deg2


@dataclass(frozen=True)
class Gain:
    """What a model gains over a simpler one it contains, in chi^2 units of the white noise variance (lower
    criteria are better, so positive gains favour the model)."""

    bic: float  # BIC on the fitted part: the simpler model's minus the model's
    heldout: float  # chi^2 on the held-out part (never fitted): the simpler model's minus the model's
    heldout_ratio: float  # held-out RMS residual of the model over the simpler one's

    def to_json(self) -> dict[str, float]:
        return {"bic_gain": round(self.bic, 1), "heldout_gain": round(self.heldout, 1),
                "heldout_ratio": round(self.heldout_ratio, 4)}


@dataclass
class Selection:
    """The evidence behind the choice: each single's gain over ``none`` (``Gain.heldout_ratio`` there against
    the nominal model as simulated) and each pair's over its singles."""

    singles: dict[str, Gain] = field(default_factory=dict)
    first: str = ""  # the best single the evidence supports over `none` ("" when none is)
    pairs: dict[tuple[str, str], Gain] = field(default_factory=dict)
    pairs_vs_none: dict[tuple[str, str], Gain] = field(default_factory=dict)  # as ``singles``
    pairs_over_first: dict[tuple[str, str], float] = field(default_factory=dict)  # score gain over ``first``
    # (over `none` when no single is supported)
    pairs_removed_pct: dict[tuple[str, str], float] = field(default_factory=dict)  # of what ``first`` leaves above
    # the noise (or `none`)
    pairs_tried: bool = False  # False: what the first leaves above the noise is less than a pair needs
    not_credible: dict[str, dict[str, str]] = field(default_factory=dict)  # effect -> parameter -> why not named

    def to_json(self) -> dict:
        return {"singles": {e: g.to_json() for e, g in self.singles.items()}, "first": self.first,
                "pairs": {"+".join(k): g.to_json() | {"score_gain_over_first": round(self.pairs_over_first[k], 1),
                                                      "removed_pct": round(self.pairs_removed_pct[k], 1),
                                                      "vs_none": self.pairs_vs_none[k].to_json()}
                          for k, g in self.pairs.items()}, "pairs_tried": self.pairs_tried,
                "not_credible": self.not_credible}


@dataclass
class FoundEffect:
    """One entry of SPEC §6's ``effects``: the effect, its reported parameters, the share of the mismatch
    it explains, the muscle it concerns (None for joint and measurement effects), and its kind; per fitted
    parameter, the range the fit allowed and its 95 % interval (SPEC §8; None: not available); the stretches
    it left out of the fit ([start_s, end_s]: an effect found before the fit)."""

    effect: str
    parameters: dict[str, float]
    explained_pct: float
    muscle: str | None = None
    kind: str = "physics"
    ranges: dict[str, list[float]] = field(default_factory=dict)
    intervals: dict[str, list[float] | None] = field(default_factory=dict)
    windows: list[list[float]] = field(default_factory=list)

    def to_json(self) -> dict:
        out = {"effect": self.effect, "parameters": self.parameters, "explained_pct": self.explained_pct,
               "ranges": self.ranges, "intervals": self.intervals}
        if self.windows:
            out["windows"] = self.windows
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
    selection: Selection | None = None  # the evidence for and against each model tried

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
