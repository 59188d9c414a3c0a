# PPO-int trained with the sensor's noise drawn each episode and nothing else of the real setup
# (agents.wrappers.NoisyIntegralFeedbackPW: 0-0.5 deg RMS, lag-1 correlation 0-0.99 at 0.01 s; the integral
# clamped), otherwise as configs/ppo_int.yml (configs/ holds the committed models' configs; this one is an experiment):
#   python train.py --config lab/agents/experiments/ppo_int_noise.yml --seed K --out-dir DIR
algo: ppo
task: repetitive
fatigue: true
randomize: first
n-envs: 2
env-wrapper: agents.wrappers.NoisyIntegralFeedbackPW
timesteps: 600000
name: ppo_integral_noise_repetitive_fatigue_random_seed{seed}
