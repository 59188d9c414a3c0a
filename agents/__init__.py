"""Controllers of KneeFES-v0 behind one interface (``agents.base.Policy``): SB3 agents (``agents.sb3``),
the open-loop oracle (``agents.oracle``), MPC (``agents.mpc``) and PID (``agents.pid``)."""

from agents.base import Policy, pw_to_action, rollout

__all__ = ["Policy", "pw_to_action", "rollout"]
