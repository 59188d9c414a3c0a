"""The observation layout, scales and termination constants of KneeFES-v0 (the class docstring's tables), shared by
the single env, the compiled step arithmetic it owns (``fes_gym.envs.step_rows``) and the native vector env."""

SAFE_RANGE_DEG = (0.0, 120.0)
PREVIEW_S = (0.1, 0.25, 0.5, 1.0)
# Observation scales: each entry is (physical value) / scale, so typical values are O(1).
ANGLE_SCALE_DEG = 90.0
VELOCITY_SCALE_DEG_S = 180.0
ERROR_SCALE_DEG = 30.0
N_HIDDEN = 10  # alpha, Fc/Fcm, Kc/Kcm, eps_c, mu per muscle (observe="full")
N_HIDDEN_DING = 14  # muscle_model="ding": alpha, E, CN, F/Fcm, A/A_rest, tau1/tau1_rest, Km/Km_rest per muscle
OBS_BOUND = 10.0  # observations are clipped to [-10, 10]: finite bounds, far outside normal values
# Observation slots (the class docstring's table), written by the env and read by name by the agents
OBS_THETA, OBS_DTHETA, OBS_REFERENCE = 0, 1, 2
OBS_PREVIEW = slice(3, 3 + len(PREVIEW_S))  # reference change to each preview instant
OBS_ERROR = OBS_PREVIEW.stop  # (reference - measured angle) / ERROR_SCALE_DEG
OBS_PREVIOUS_ACTION = OBS_ERROR + 1  # n_act slots, then the episode progress
# Termination: a fixed penalty plus the cost of a 30 deg error held for the rest of the episode, so that
# leaving the safe range never pays better than staying in it.
TERMINATION_PENALTY = 100.0
TERMINATION_ERROR_DEG = 30.0
# Reach task (Eq. 13-14): end-state cost w_err * ((theta_f - 30)^2 + (REACH_VELOCITY_S * theta_f')^2) * 1 s.
REACH_VELOCITY_S = 0.2
