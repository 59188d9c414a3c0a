# PPO on the track task (90 -> 30 deg) of S6L. results/models/ppo_track_S6L: python train.py --config configs/ppo_track.yml --out-dir results/models
algo: ppo
task: track
subject: S6L
n-envs: 2
timesteps: 500000
max-minutes: 10
seed: 0
