# Plain PPO on the fatigued repetitive task, legs and Fcm drawn each episode (both Fcm values).
# results/models/ppo_repetitive_fatigue_random_seed{0..4}: python train.py --config configs/ppo.yml --seed K --out-dir results/models
algo: ppo
task: repetitive
fatigue: true
randomize: both
n-envs: 2
timesteps: 100000
threads: 1
name: ppo_repetitive_fatigue_random_seed{seed}
