"""Index layout of the flat parameter vector that the compiled kernels read.

Numba kernels take one ``float64`` array instead of Python objects; these integer
constants name its slots. ``LegParams.to_array`` (``params.py``) fills it.
"""

# Per-muscle block (quadriceps at QUAD, hamstrings at HAM).
FCM = 0  # maximal isometric force Fcm,0 (N)
KCM = 1  # maximal stiffness Kcm,0 (N/m)
LC0 = 2  # contractile-element rest length (m)
L0 = 3  # muscle-tendon rest length (m)
LEXT = 4  # muscle-tendon length at full extension (m)
ARM = 5  # moment arm r (m)
SIGN = 6  # +1 quadriceps (lengthens with flexion), -1 hamstrings (Eq. 1)
KS = 7  # series-element stiffness (N/m)
UC = 8  # contraction rate (1/s)
UR = 9  # relaxation rate (1/s)
TAU_C = 10  # contraction phase (s)
TAU_R = 11  # transition phase (s)
B_FL = 12  # force-length shape b
C1 = 13  # recruitment plateau
C2 = 14  # recruitment slope
C3 = 15  # recruitment inflexion (fraction of the recruitment scale pw_scale_us)
MU_MIN = 16  # fatigue: lowest fitness
T_FAT = 17  # fatigue time constant (s)
T_REC = 18  # recovery time constant (s)
MUSCLE_SIZE = 19

QUAD = 0
HAM = MUSCLE_SIZE

# Joint block.
JOINT = 2 * MUSCLE_SIZE
J = JOINT + 0  # shank-foot inertia about the knee (kg m^2)
B = JOINT + 1  # viscosity (N m s/rad)
K = JOINT + 2  # static torque coefficient (N m)
THETA0 = JOINT + 3  # rest angle (rad)
PW_MAX = JOINT + 4  # the leg's safety limit (us, <= 420): what may be delivered, not Eq. 3's scale
FREQ = JOINT + 5  # stimulation frequency (Hz)
FATIGUE_ON = JOINT + 6  # 1.0 integrates the fitness states, 0.0 holds them
PW_SCALE = JOINT + 7  # Eq. 3's normalisation of PW (us): a model parameter, default 420
N_PARAMS = JOINT + 8

# State vector.
THETA = 0  # knee angle (rad), 0 = full extension, flexion positive
OMEGA = 1  # dtheta/dt (rad/s)
KC_Q, FC_Q, EPSC_Q = 2, 3, 4
KC_H, FC_H, EPSC_H = 5, 6, 7
MU_Q, MU_H = 8, 9
N_STATE = 10
