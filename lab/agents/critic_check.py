"""Can a SAC critic tell which of two nearby actions is better? Its action gradient is all the actor learns
from, so a critic that cannot rank ``a + delta`` against ``a - delta`` as the return does holds the policy where
it is, however long it trains.

    python -m lab.agents.critic_check MODEL.zip [MODEL.zip ...] [--subject S9L] [--delta 0.05] [--states 30]
                                  [--samples 16] [--horizon 80]

Along the model's deterministic episode on ``--subject`` (its training task, Fcm first-identified, no
randomisation), at ``--states`` steps drawn at random, the first action is moved by +-``delta`` (action units:
0.05 is 21 us of PW at 420 us) and the episode continued ``--samples`` times with the stochastic policy (the one
the critic values), common random numbers for the two branches. The soft return over ``--horizon`` steps,
``sum_t gamma^t (r_t - alpha log pi(a_t | s_t))`` (t >= 1 for the log term), estimates ``Q(s, a)``; its
difference between the branches, ``dG``, is compared with the critic's, ``dQ`` (the smaller of its two
heads, as SAC's actor loss uses). Printed per model: how often the signs agree (all states, and those where
``|dG|`` exceeds twice its standard error), the correlation, and the medians of ``|dG|``, its standard error and
``|dQ|``.
"""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fes_gym.cli.common import ArgumentParser, UsageError, finite_float, int_in, run
from fes_gym.subjects import SUBJECTS


@dataclass(frozen=True)
class CriticCheck:
    """Per drawn state: the critic's ``dq``, the Monte Carlo ``dg`` and its standard error ``dg_se``."""

    model: str
    subject: str
    delta: float
    alpha: float
    dq: np.ndarray
    dg: np.ndarray
    dg_se: np.ndarray

    def summary(self) -> str:
        resolved = np.abs(self.dg) > 2 * self.dg_se
        agree = np.sign(self.dq) == np.sign(self.dg)
        there = f"{agree[resolved].mean():.2f}" if resolved.any() else "-"
        return (f"{self.model} {self.subject} delta {self.delta:g} (entropy coefficient {self.alpha:.4f}): "
                f"{len(self.dg)} states, sign of dG resolved on {int(resolved.sum())}; signs agree {agree.mean():.2f} "
                f"(resolved: {there}); corr(dQ, dG) {np.corrcoef(self.dq, self.dg)[0, 1]:+.2f}; median |dG| "
                f"{np.median(np.abs(self.dg)):.4f} (standard error {np.median(self.dg_se):.4f}), median |dQ| "
                f"{np.median(np.abs(self.dq)):.4f}")


def _model_and_env(path: Path, subject: str):
    """The model and its training env (leg ``subject``, Fcm first-identified, no randomisation), as SB3Policy
    reads them from the model's JSON."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    from agents.sb3 import SB3Policy

    policy = SB3Policy(path)
    model = policy.model
    if not isinstance(model, SAC):  # TQC's critic gives quantiles; CrossQ's is batch-renormalised, in train mode
        has = "no Q critic" if getattr(model, "critic", None) is None else "not SAC's critic"
        raise UsageError(f"{path}: a {policy.name.lower()} model has {has} to check (SAC only)")
    kwargs = {k: v for k, v in policy.env_kwargs.items() if k != "randomize"}
    env = gym.make("fes_gym:KneeFES-v0", **{**kwargs, "subject": subject, "fcm": "first"})
    return model, policy.wrap(env)


def _soft_return(env, action, model, alpha: float, horizon: int, seed: int) -> float:
    import torch

    torch.manual_seed(seed)
    total = 0.0
    for t in range(horizon):
        obs, reward, terminated, truncated, _ = env.step(action)
        total += model.gamma ** t * reward
        if terminated or truncated:
            break
        with torch.no_grad():
            sampled, log_prob = model.policy.actor.action_log_prob(torch.as_tensor(obs[None]))
        action = sampled.numpy()[0]
        total -= model.gamma ** (t + 1) * alpha * float(log_prob)
    return total


def check_critic(path: Path, subject: str = "S9L", delta: float = 0.05, n_states: int = 30, n_samples: int = 16,
                 horizon: int = 80, seed: int = 0) -> CriticCheck:
    """The comparison of the module docstring for the model at ``path``."""
    import torch

    model, env = _model_and_env(Path(path), subject)
    fixed = model.ent_coef_optimizer is None  # a fixed ent_coef, or the automatic one's current value
    alpha = float(model.ent_coef_tensor if fixed else model.log_ent_coef.detach().exp())
    n_steps = env.unwrapped.n_steps
    if n_steps <= horizon + n_states:
        raise UsageError(f"{path}: an episode of {n_steps} steps is too short for --horizon {horizon} "
                         f"and --states {n_states}")
    drawn = set(np.random.default_rng(seed).choice(n_steps - horizon, n_states, replace=False).tolist())
    obs, _ = env.reset(seed=seed)
    snapshots = []  # at the drawn steps: (env before the step, its observation, the deterministic action)
    for k in range(n_steps):
        action, _ = model.predict(obs, deterministic=True)
        if k in drawn:
            snapshots.append((copy.deepcopy(env), obs, action))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    if len(snapshots) < n_states:
        raise UsageError(f"{path}: the deterministic episode ended at step {k + 1} of {n_steps}, before the "
                         "drawn states")
    dq, dg, se = [], [], []
    for before, obs, action in snapshots:
        up, down = np.clip(action + delta, -1.0, 1.0), np.clip(action - delta, -1.0, 1.0)
        with torch.no_grad():
            q = [min(head.item() for head in model.critic(torch.as_tensor(obs[None]), torch.as_tensor(a[None])))
                 for a in (up, down)]
        diffs = [_soft_return(copy.deepcopy(before), up, model, alpha, horizon, seed + j)
                 - _soft_return(copy.deepcopy(before), down, model, alpha, horizon, seed + j) for j in range(n_samples)]
        dq.append(q[0] - q[1])
        dg.append(np.mean(diffs))
        se.append(np.std(diffs, ddof=1) / np.sqrt(n_samples))
    return CriticCheck(Path(path).stem, subject, delta, alpha, np.array(dq), np.array(dg), np.array(se))


def _main(argv: list[str] | None) -> int:
    p = ArgumentParser(prog="python -m lab.agents.critic_check", description=__doc__.split("\n\n")[0])
    p.add_argument("models", nargs="+", type=Path, metavar="MODEL", help="SAC models (zip, its JSON beside it)")
    p.add_argument("--subject", default="S9L", choices=list(SUBJECTS))
    p.add_argument("--delta", type=finite_float(0.0, 1.0, lo_open=True), default=0.05,
                   help="action change, action units (default 0.05: 21 us at 420 us)")
    p.add_argument("--states", type=int_in(2), default=30, help="states drawn along the episode (default 30)")
    p.add_argument("--samples", type=int_in(2), default=16, help="stochastic continuations a branch (default 16)")
    p.add_argument("--horizon", type=int_in(2), default=80, help="steps of each continuation (default 80)")
    args = p.parse_args(argv)
    for path in args.models:
        if not path.is_file():
            raise UsageError(f"no such model file {path}")
    import torch

    torch.set_num_threads(1)
    for path in args.models:
        print(check_critic(path, args.subject, args.delta, args.states, args.samples, args.horizon).summary())
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line; bad arguments: one line on stderr, exit code 2."""
    return run(_main, argv, prog="python -m lab.agents.critic_check")


if __name__ == "__main__":
    sys.exit(main())
