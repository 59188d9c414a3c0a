# SAC on the track task of S6L, stopped by wall clock (203737 steps in 28 min when it was made).
# results/models/sac_track_S6L: python train.py --config configs/sac_track.yml --out-dir results/models
algo: sac
task: track
subject: S6L
timesteps: 300000
max-minutes: 28
seed: 0
