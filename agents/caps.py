"""SAC with CAPS, the action-smoothness regularisation of Mysore et al. (2021), "Regularizing action policies
for smooth control with reinforcement learning", ICRA.

Plain SAC's deterministic policies on the most sensitive leg (S9L) change their PW by 11-75 us RMS from one 50 ms
step to the next, PPO-int's by 4-6 us (``python -m lab.agents.cycles``, docs/experiments/plain_sac.md,
session 15): SAC's critic
ranks nearby actions there no better than a coin (session 13), so its actor follows noise. CAPS adds to the actor's loss

    lambda_temporal * mean ||mu(s) - mu(s')||  +  lambda_spatial * mean ||mu(s) - mu(s + N(0, spatial_std^2))||

(mu: the deterministic action, s' the next state of a stored transition), which keeps the actor from changing
its action faster than the critic's evidence warrants. The terms are added to the actor's gradient by a hook on
its optimiser (``torch.optim.Optimizer.register_step_pre_hook``), on a replay batch drawn for them, so the rest
of SB3's SAC is unchanged; with both weights 0 no hook is installed and the algorithm is SAC's.
"""

from __future__ import annotations

import inspect
import math

import torch as th
from stable_baselines3 import SAC


class CapsSAC(SAC):
    """SB3's SAC plus the CAPS smoothness terms (weights ``lambda_temporal``, ``lambda_spatial`` >= 0; the
    spatial perturbation's standard deviation ``spatial_std``, in the observation's own units)."""

    def __init__(self, *args, lambda_temporal: float = 0.0, lambda_spatial: float = 0.0, spatial_std: float = 0.05,
                 **kwargs):
        for name, value in (("lambda_temporal", lambda_temporal), ("lambda_spatial", lambda_spatial),
                            ("spatial_std", spatial_std)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.lambda_temporal = float(lambda_temporal)
        self.lambda_spatial = float(lambda_spatial)
        self.spatial_std = float(spatial_std)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()  # also on load, before the saved weights and optimiser state are put in
        if self.lambda_temporal > 0.0 or self.lambda_spatial > 0.0:
            self.actor.optimizer.register_step_pre_hook(self._add_smoothness_gradient)

    def smoothness_loss(self, observations: th.Tensor, next_observations: th.Tensor) -> th.Tensor:
        """The CAPS terms on a batch of transitions (weighted and summed)."""
        mu = self.actor(observations, deterministic=True)
        loss = th.zeros(())
        if self.lambda_temporal > 0.0:
            mu_next = self.actor(next_observations, deterministic=True)
            loss = loss + self.lambda_temporal * th.linalg.vector_norm(mu - mu_next, dim=1).mean()
        if self.lambda_spatial > 0.0:
            nearby = observations + self.spatial_std * th.randn_like(observations)
            mu_nearby = self.actor(nearby, deterministic=True)
            loss = loss + self.lambda_spatial * th.linalg.vector_norm(mu - mu_nearby, dim=1).mean()
        return loss

    def _add_smoothness_gradient(self, optimizer, args, kwargs) -> None:
        # SAC.train has just back-propagated the actor's loss into the gradients; this adds the CAPS terms'
        batch = self.replay_buffer.sample(self.batch_size, env=self._vec_normalize_env)
        with th.enable_grad():
            self.smoothness_loss(batch.observations, batch.next_observations).backward()


# SAC's keywords and the three above, as train.py's --hyperparams and agents.sb3.saved_algo read an algorithm's
# __init__ (its own signature is *args, **kwargs)
CapsSAC.__init__.__signature__ = inspect.signature(SAC.__init__).replace(parameters=[
    *inspect.signature(SAC.__init__).parameters.values(),
    *(p for p in inspect.signature(CapsSAC.__init__).parameters.values() if p.kind is inspect.Parameter.KEYWORD_ONLY)])
