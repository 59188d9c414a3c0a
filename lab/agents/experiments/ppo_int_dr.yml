# PPO-int trained through a new real setup each episode (agents.wrappers.RandomisedIntegralFeedbackPW: the sensor's
# zero, coloured noise and gaps, the muscles' delays, fes_gym.envs.real_setup.SETUP_RANGES; the integral clamped),
# otherwise as configs/ppo_int.yml (configs/ holds the committed models' configs; this one is an experiment):
#   python train.py --config lab/agents/experiments/ppo_int_dr.yml --seed K --out-dir DIR
algo: ppo
task: repetitive
fatigue: true
randomize: first
n-envs: 2
env-wrapper: agents.wrappers.RandomisedIntegralFeedbackPW
timesteps: 600000
name: ppo_integral_dr_repetitive_fatigue_random_seed{seed}
