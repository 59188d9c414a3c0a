# Hyperparameters of the SB3 baselines on KneeFES-v0, one block per algorithm.
# Each block is in rl-zoo3's format (env id -> keys of rl_zoo3/hyperparams/<algo>.yml); rl-zoo3 reads one
# algorithm per file, so write the block out first:
#   python -m agents.hyperparams sac > sac.yml
#   python -m rl_zoo3.train --algo sac --gym-packages fes_gym --env KneeFES-v0 --conf-file sac.yml
# train.py reads this file directly; its command-line options override env_kwargs and n_timesteps.
# The residual SAC of the fatigued repetitive task (results/models/sac_residual_repetitive_fatigue_random_seed0.json
# records its exact command) is this block with train.py's --env-wrapper agents.residual.ResidualOnFeedforward
# --randomize first --hyperparams gamma:0.95 learning_rate:3e-4 ent_coef:auto_0.005
sac:
  KneeFES-v0:
    n_timesteps: !!float 1.2e5
    policy: 'MlpPolicy'
    env_kwargs:
      task: 'track'
      subject: 'S6L'
      # training reward only (evaluation uses the paper's cost, w_co = 0): without it SAC settled on
      # co-contraction (mean R_co 0.5, E_mus 2.1 x the oracle's after 60k steps)
      w_co: 1.0
    # PW = max(b, 0) * PW_max: "off" reachable at full entropy (see agents/wrappers.py)
    env_wrapper: agents.wrappers.RectifiedPW
    learning_rate: !!float 7.3e-4
    buffer_size: 200000
    batch_size: 256
    learning_starts: 1000
    gamma: 0.98
    tau: 0.02
    train_freq: 8
    gradient_steps: 8
    ent_coef: 'auto'
    policy_kwargs: "dict(net_arch=[128, 128])"
# SAC with CAPS action smoothness (agents/caps.py; train.py only: rl-zoo3 has no such algorithm): SAC's block
# plus the weights of its two terms; lambda_temporal 0.1 is a plausible value, not from the CAPS paper (whose
# rewards, and so its critics' scale, differ from ours): docs/experiments/plain_sac.md, session 15
sac_caps:
  KneeFES-v0:
    n_timesteps: !!float 1.2e5
    policy: 'MlpPolicy'
    env_kwargs:
      task: 'track'
      subject: 'S6L'
      w_co: 1.0
    env_wrapper: agents.wrappers.RectifiedPW
    learning_rate: !!float 7.3e-4
    buffer_size: 200000
    batch_size: 256
    learning_starts: 1000
    gamma: 0.98
    tau: 0.02
    train_freq: 8
    gradient_steps: 8
    ent_coef: 'auto'
    policy_kwargs: "dict(net_arch=[128, 128])"
    lambda_temporal: 0.1
    lambda_spatial: 0.0
# TQC (sb3-contrib): SAC's block with distributional critics, rl-zoo3's defaults for them (25 quantiles per
# critic, the 2 highest of each dropped); docs/experiments/plain_sac.md, session 9, has five seeds of it to ~190k steps
tqc:
  KneeFES-v0:
    n_timesteps: !!float 1.2e5
    policy: 'MlpPolicy'
    env_kwargs:
      task: 'track'
      subject: 'S6L'
      w_co: 1.0
    env_wrapper: agents.wrappers.RectifiedPW
    learning_rate: !!float 7.3e-4
    buffer_size: 200000
    batch_size: 256
    learning_starts: 1000
    gamma: 0.98
    tau: 0.02
    train_freq: 8
    gradient_steps: 8
    ent_coef: 'auto'
    top_quantiles_to_drop_per_net: 2
    policy_kwargs: "dict(net_arch=[128, 128], n_critics=2, n_quantiles=25)"
# CrossQ (sb3-contrib, Bhatt et al. 2024): SAC without target networks, its critics batch-renormalised on the
# current and next transitions together; sb3-contrib's defaults for the rest (learning rate 1e-3, Adam betas
# (0.5, 0.999), the actor updated every 3rd critic update). Widths as SAC's block (CrossQ's paper: 1024-wide
# critics, more than two cores give five seeds); docs/experiments/plain_sac.md, session 11
crossq:
  KneeFES-v0:
    n_timesteps: !!float 1.2e5
    policy: 'MlpPolicy'
    env_kwargs:
      task: 'track'
      subject: 'S6L'
      w_co: 1.0
    env_wrapper: agents.wrappers.RectifiedPW
    learning_rate: !!float 1e-3
    buffer_size: 200000
    batch_size: 256
    learning_starts: 1000
    gamma: 0.98
    train_freq: 8
    gradient_steps: 8
    ent_coef: 'auto'
    policy_delay: 3
    policy_kwargs: "dict(net_arch=dict(pi=[128, 128], qf=[128, 128]))"
ppo:
  KneeFES-v0:
    n_timesteps: !!float 3e5
    policy: 'MlpPolicy'
    n_envs: 2
    env_kwargs:
      task: 'track'
      subject: 'S6L'
    n_steps: 512
    batch_size: 128
    n_epochs: 10
    learning_rate: !!float 3e-4
    gamma: 0.98
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
