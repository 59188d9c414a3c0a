"""Identify a leg from recordings: least squares on the fast simulator, with 95 % intervals (SPEC 7).

Command line::

    python -m fes_gym.identify REC.csv [REC.csv ...] --template S6L --out LEG.toml [--report DIR]

What is fitted, each value starting from the template leg (``PARAMETERS`` lists names, units, bounds):

- the joint: gravity torque K, viscosity B, and the angle sensor's zero (a measurement effect, reported
  apart); the inertia J is held: the angle alone shows only the ratios of torques to J (SPEC 7). Where the
  recordings hold free swings of 5 deg or more (releases after a burst, falls), K and B are the ones those
  swings show (``fes_gym.swings.joint_from_swings``) and are held there while the muscles are fitted: fitted
  on the whole recordings, B traded with the muscles' relaxation (a real knee: damping ratio 0.14 against its
  swings' 0.084);
- per stimulated muscle: force scale Fcm (Kcm follows it, SPEC 3), recruitment slope c2 and inflexion
  c3 (Eq. 3), calcium rates Uc, Ur (Eq. 4), an electromechanical delay, and how the stimulation
  current moves the recruitment curve.

The current acts through the charge per pulse: a pulse at current I recruits like a pulse of
``PW (I / I_ref)^gamma`` at the reference current ``I_ref`` (that of the first recording stimulating the
muscle; recording metadata ``current_quadriceps_ma``, ``current_hamstrings_ma``), which moves the
curve of Eq. 3 exactly as ``c2 -> c2 (I / I_ref)^gamma, c3 -> c3 (I_ref / I)^gamma``. ``gamma = 1``
(charge, a plausible value) is held unless the recordings hold two currents for that muscle.

The delay is the leg's (``MuscleParams.delay_s``), simulated as ``fes_gym.simulator.delayed_commands`` says:
the shared delay shifts the simulated angle in time (smooth in the delay), and with two muscles, the later
muscle's PW command by the difference.
The fit starts from a coarse grid of each muscle's threshold and force, then least squares. A parameter
whose 95 % interval is wider than its value is held at the template's value and the fit redone (a warning
says when that costs more than a tenth of the NRMSD); intervals come from the Jacobian at the optimum,
the residual variance inflated by the residual's integrated autocorrelation time (samples of a
recording are not independent). Samples inside a recording's ``angle_gaps_s`` are not fitted.
Everything fitted is in the leg file (SPEC 3: delays, sensor zero, reference currents and exponents), so
``fes_gym.simulator.simulate`` of the leg reproduces ``model_angle``. A fitted value that ends at a bound
of ``PARAMETERS`` is reported as not identified ("at its bound"), though the leg keeps it (the fit used it).

The package by concern: ``parameters`` (what is fitted, its units and bounds), ``result`` (``IdentifyResult``),
``legs`` (values into a leg; a recording's model angle, currents and rests), ``fit`` (``identify``),
``outputs`` (the leg file, identify.json, figures and the command line).
"""

from fes_gym.identify.fit import (
    autocorrelation_time,
    free_swings,
    identify,
    measured_at_rest,
)
from fes_gym.identify.legs import (
    leg_with,
    model_angle,
    recording_current_ma,
    recording_names,
    reference_currents,
    rest_offset_deg,
    rest_rms_deg,
    stimulates,
    template_values,
)
from fes_gym.identify.outputs import (
    figure_png,
    identify_json,
    leg_toml,
    main,
    write_identify_json,
    write_leg_toml,
)
from fes_gym.identify.parameters import (
    ADDITIVE,
    CHARGE_EXPONENT,
    JOINT_PARAMETERS,
    MUSCLE_PARAMETERS,
    MUSCLES,
    PARAMETERS,
    SHARED_MUSCLE_PARAMETERS,
    at_bound,
    muscle_parameters,
    parameters_for,
)
from fes_gym.identify.result import (
    IdentifyError,
    IdentifyResult,
)

__all__ = [
    "ADDITIVE",
    "CHARGE_EXPONENT",
    "IdentifyError",
    "IdentifyResult",
    "JOINT_PARAMETERS",
    "MUSCLES",
    "MUSCLE_PARAMETERS",
    "PARAMETERS",
    "SHARED_MUSCLE_PARAMETERS",
    "at_bound",
    "autocorrelation_time",
    "figure_png",
    "free_swings",
    "identify",
    "identify_json",
    "leg_toml",
    "leg_with",
    "main",
    "measured_at_rest",
    "model_angle",
    "muscle_parameters",
    "parameters_for",
    "recording_current_ma",
    "recording_names",
    "reference_currents",
    "rest_offset_deg",
    "rest_rms_deg",
    "stimulates",
    "template_values",
    "write_identify_json",
    "write_leg_toml",
]
