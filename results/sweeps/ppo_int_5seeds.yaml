# 5 training seeds of PPO-int at a short budget: the sweep-timing check (issue 13's target: a 5-seed sweep in
# <= 1.2x its slowest single run per core used). python sweep.py results/sweeps/ppo_int_5seeds.yaml
seeds: [0, 1, 2, 3, 4]
algorithms: [ppo]
tasks: [repetitive]
train:
  timesteps: 60000
  fatigue: true
  randomize: first
  n-envs: 1
  env-wrapper: agents.wrappers.IntegralFeedbackPW
