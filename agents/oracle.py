"""Open-loop oracle: replays a synthesised PW pattern (a SPEC 5 protocol file or arrays) step by step.

Pulse k of the env at t_k = k dt gets the PW in force at t_k (the last pattern sample at or before it,
as SPEC 1-2 and ``fes_gym.simulator`` read a protocol), so the env delivers the pattern exactly; after
the pattern ends nothing is stimulated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.base import Policy, pw_to_action
from fes_gym.io import read_protocol
from fes_gym.model import PW_SAFETY_LIMIT_US


class OracleReplay(Policy):
    name = "oracle"

    def __init__(self, t_s, pw_q_us, pw_h_us=None, *, source: str = "", subject: str = ""):
        self.t_s = np.asarray(t_s, dtype=np.float64)
        self.pw_q_us = np.asarray(pw_q_us, dtype=np.float64)
        self.pw_h_us = np.zeros_like(self.pw_q_us) if pw_h_us is None else np.asarray(pw_h_us, dtype=np.float64)
        if self.t_s.ndim != 1 or self.t_s.shape != self.pw_q_us.shape or self.t_s.shape != self.pw_h_us.shape:
            raise ValueError("oracle pattern: t_s, pw_q_us and pw_h_us must be 1-D arrays of one length")
        if not (np.all(np.isfinite(self.pw_q_us)) and np.all(np.isfinite(self.pw_h_us))):
            raise ValueError("oracle pattern contains NaN or infinite pulse widths")
        self.source = source
        self.subject = subject

    @classmethod
    def from_protocol(cls, path: str | Path) -> "OracleReplay":
        """A pattern written by ``fes_gym.synthesis.write_pattern`` (checked: PW in [0, 420] us)."""
        proto = read_protocol(path, PW_SAFETY_LIMIT_US)
        return cls(proto.t_s - proto.t_s[0], proto.pw_q_us, proto.pw_h_us, source=str(path),
                   subject=proto.metadata.get("subject", ""))

    @classmethod
    def synthesised(cls, leg, strategy: str) -> "OracleReplay":
        """Synthesise the pattern now, on one thread: ``strategy1`` (track, about 0.2 s) or ``reduced``
        (repetitive, 1-2 s)."""
        from fes_gym import synthesis
        from fes_gym.synthesis.runtime import single_threaded

        with single_threaded():  # small linear algebra, short rollouts: threads only contend (S9L: 2 s, not 2 min)
            result = synthesis.STRATEGIES[strategy](leg)
        if not result.success:
            raise synthesis.SynthesisFailed(f"synthesis {strategy} for {leg.name} failed: {result.message}")
        t, pw_q, pw_h = result.protocol()
        return cls(t, pw_q, pw_h, source=f"synthesised now ({strategy})", subject=leg.name)

    def reset(self, env) -> None:
        self.pw_max_us = env.pw_max_us
        self.n_act = env.action_space.shape[0]

    def pw_at(self, t_s: float) -> tuple[float, float]:
        if t_s > self.t_s[-1] + 1e-9:
            return 0.0, 0.0
        i = max(int(np.searchsorted(self.t_s, t_s + 1e-9, side="right")) - 1, 0)
        return float(self.pw_q_us[i]), float(self.pw_h_us[i])

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        # pw_to_action clips, so a pattern above the env's PW_max still cannot exceed it
        return pw_to_action(self.pw_at(info["t_s"])[: self.n_act], self.pw_max_us)
