# Plain SAC through agents.wrappers.HistoryIntegralPW (the last 0.15 s of velocity, error and PW observed) on the
# fatigued repetitive task, legs drawn each episode. results/models/sac_repetitive_fatigue_random_seed{0..4}:
#   python train.py --config configs/sac.yml --seed K --out-dir results/models
# The run is limited by wall clock (max-minutes): the committed seeds reached 744k-753k steps on a 2-core machine
# with five runs at once (timesteps_done in each JSON); on another machine the same config stops elsewhere.
algo: sac
task: repetitive
fatigue: true
randomize: first
env-wrapper: agents.wrappers.HistoryIntegralPW
hyperparams: [gamma:0.95, learning_rate:3e-4, ent_coef:auto_0.005, gradient_steps:2]
target-entropy: -3
timesteps: 2000000
max-minutes: 105
threads: 1
save-replay-buffer: true
name: sac_repetitive_fatigue_random_seed{seed}
