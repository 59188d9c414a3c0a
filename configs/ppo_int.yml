# PPO-int: PPO through agents.wrappers.IntegralFeedbackPW on the fatigued repetitive task, legs drawn each episode.
# The committed models results/models/ppo_integral_repetitive_fatigue_random_seed{0..4} were each made by
#   python train.py --config configs/ppo_int.yml --seed K --out-dir results/models
# (their JSON records the same options).
algo: ppo
task: repetitive
fatigue: true
randomize: first
n-envs: 2
env-wrapper: agents.wrappers.IntegralFeedbackPW
timesteps: 600000
name: ppo_integral_repetitive_fatigue_random_seed{seed}
