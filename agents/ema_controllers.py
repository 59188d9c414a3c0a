"""The EMA lab's knee controllers (PID, PID-ILC, PID-ES) exactly as the lab ran them, one loop pass at a time.

Read from ``lara-unb/ema_controllers`` (branch ``fixingEScontrol``, ``scripts/control_knee.py`` of 2019-06-27,
cd0f616, and ``scripts/ema/modules/control.py``), including what the code does differently from what it says:

- the PID's derivative uses the control output two passes back where its signature says the last error
  (``pid(thisError, u[-1], u[-2], ...)`` for ``pid(this_error, lastcontrolaction, last_error, ...)``);
- PID-ES passes each gain's previous value as the high-pass filter's last output
  (``pid_es2(jcost, jcost_vector[-1], Kp_vector[-1], ...)`` for ``(jcost, last_j_cost, last_y, ...)``).

Both are replicated, since they are what drove the real leg; offline, the logged error sequence run through
``LabController`` reproduces the logged u (``replay_offline``), which the tests and the twin check.

Ts = 1 / freq, the loop's nominal rate: the logs settle it (the logged u is reproduced with Ts equal to the
logged loop period, 10 ms in one trial and 20 ms in the others, and not with the 100 Hz of the committed code).
The PID saturates at +-1 with the integral held (anti-windup) and resets the integral whenever the new u or the
last one is 0 (``np.sign(lastu * newu)`` is 0: at start and on a switch of muscle through 0). While the
controller is off the loop still runs: u = 0, integral 0, gains held, the ES cost computed.

The PW map: u < 0 drives the hamstrings with PW = round(|u| (500 - pw_min_h) + pw_min_h), u >= 0 the
quadriceps with PW = round(u (500 - pw_min_q) + pw_min_q), so the quadriceps gets pw_min_q even at u = 0; the
other muscle gets 0, or its pw_min with the lab's co-activation option (not logged: read off the PW it
delivered). These reach 500 us, above this project's 420 us limit: a replay of what the lab delivered, never a
controller of this project.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

PW_TOP_US = 500.0
U_LIMIT = 1.0
ILC_LIMIT = 1.5  # the ILC term's own saturation
# PID-ES: each gain's dither amplitude (fraction of A) and phase offset (rad), Kp, Ki, Kd
ES_AMPLITUDE_FRACTION = (1.0, 1.0 / 4.0, 1.0 / 16.0)
ES_PHASE_OFFSET_RAD = (0.0, 0.1745, 0.523)
GAINS = ("kp", "ki", "kd")
LAB_LOOP_HZ = (50.0, 100.0, 150.0)  # the loop rates (freq) of the lab's code and of its logs


@dataclass(frozen=True)
class LabSettings:
    """What the lab's settings screen set (``ema_control.GUI_ROWS`` names) and the loop rate (Hz)."""

    controller: str  # "pid", "pid-ilc", "pid-es"
    loop_hz: float
    kp: float
    ki: float
    kd: float
    step_time_s: float = 5.0
    ilc_alpha: float = 0.0
    ilc_beta: float = 0.0
    ilc_gamma: float = 0.0
    es_amplitude: float = 0.0
    es_frequency_hz: float = 0.0
    es_phase_rad: float = 0.0
    es_rc: float = 0.0
    es_gain: float = 0.0
    pw_min_q_us: float = 0.0
    pw_min_h_us: float = 0.0
    co_activation: bool = False

    @classmethod
    def from_log(cls, log) -> "LabSettings":
        """The settings of a ``fes_gym.datasets.ema_control.ClosedLoopLog``."""
        names = cls.__dataclass_fields__.keys() - {"controller", "loop_hz", "co_activation"}
        return cls(controller=log.controller, loop_hz=log.loop_hz, co_activation=log.co_activation,
                   **{k: log.settings[k] for k in names})


def lab_round(x: float) -> float:
    """Python 2's round (the lab's), half away from zero; Python 3 rounds half to even."""
    return math.copysign(math.floor(abs(x) + 0.5), x)


def lab_pw_us(u: float, pw_min_q_us: float, pw_min_h_us: float, co_activation: bool = False) -> tuple[float, float]:
    """(quadriceps, hamstrings) PW (us) the lab commanded for u (module docstring)."""
    if u < 0:
        return pw_min_q_us if co_activation else 0.0, lab_round(abs(u) * (PW_TOP_US - pw_min_h_us) + pw_min_h_us)
    return lab_round(abs(u) * (PW_TOP_US - pw_min_q_us) + pw_min_q_us), pw_min_h_us if co_activation else 0.0


def lab_pid(error: float, last_u: float, last_error: float, last_integral: float, ts_s: float,
            gains: tuple[float, float, float]) -> tuple[float, float]:
    """``control.py``'s ``pid``: (u, integral). The caller passes u two passes back as ``last_error``."""
    kp, ki, kd = gains
    integral = last_integral + error * ts_s
    u = kp * error + ki * integral + kd * (error - last_error) / ts_s
    if u > U_LIMIT:
        u, integral = U_LIMIT, last_integral
    elif u < -U_LIMIT:
        u, integral = -U_LIMIT, last_integral
    if not np.sign(last_u * u):
        integral = 0.0
    return u, integral


def lab_es_gain(jcost: float, last_jcost: float, last_gain: float, last_hat: float, ts_s: float, t_s: float,
                amplitude: float, frequency_hz: float, phase_rad: float, rc: float, k: float) -> tuple[float, float]:
    """``control.py``'s ``pid_es2``: (gain, its integrator), both kept >= 0; ``last_gain`` enters as the
    high-pass filter's last output, as the lab called it."""
    omega = 2.0 * np.pi * frequency_hz
    high_pass = rc * (last_gain + jcost - last_jcost)
    hat = last_hat + high_pass * np.sin(omega * t_s + phase_rad) * k * ts_s
    gain = hat + amplitude * np.sin(omega * t_s + phase_rad)
    return max(gain, 0.0), max(hat, 0.0)


@dataclass
class LabController:
    """One loop pass at a time: ``step(error_deg, t_s, on)`` -> u, the lab's error being reference - pitch (deg)
    and t_s the loop's clock (the ES dither's phase follows it)."""

    settings: LabSettings
    u_history: list[float] = field(default_factory=lambda: [0.0, 0.0])
    integral: float = 0.0
    gains: dict[str, float] = field(default_factory=dict)
    hats: dict[str, float] = field(default_factory=dict)
    last_jcost: float = 0.0
    ilc_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ilc_u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ilc_index: int = 0
    was_on: bool = False

    def __post_init__(self):
        self.gains = self.gains or {g: getattr(self.settings, g) for g in GAINS}
        self.hats = self.hats or dict(self.gains)

    @property
    def ts_s(self) -> float:
        return 1.0 / self.settings.loop_hz

    def _enable(self) -> None:
        """What the settings callback does when the controller is switched on: gains (and ES integrators) to
        the set values, an empty ILC memory of step_time x freq passes."""
        self.gains = {g: getattr(self.settings, g) for g in GAINS}
        self.hats = dict(self.gains)
        n = int(self.settings.step_time_s * self.settings.loop_hz)
        self.ilc_error, self.ilc_u = np.zeros(n), np.zeros(n)

    def _es_gains(self, jcost: float, t_s: float) -> dict[str, float]:
        s = self.settings
        new = {}
        for g, frac, offset in zip(GAINS, ES_AMPLITUDE_FRACTION, ES_PHASE_OFFSET_RAD):
            new[g], self.hats[g] = lab_es_gain(jcost, self.last_jcost, self.gains[g], self.hats[g], self.ts_s, t_s,
                                               s.es_amplitude * frac, s.es_frequency_hz, s.es_phase_rad + offset,
                                               s.es_rc, s.es_gain)
        return new

    def _ilc(self, error: float, u_pid: float) -> float:
        s, i = self.settings, self.ilc_index
        if self.ilc_error[i] == 0:  # the memory's first cycle: PID alone
            u = u_pid
        else:
            learned = min(max(self.ilc_u[i] + s.ilc_gamma * self.ilc_error[i], -ILC_LIMIT), ILC_LIMIT)
            u = s.ilc_alpha * learned + s.ilc_beta * u_pid
        u = min(max(u, -U_LIMIT), U_LIMIT)
        self.ilc_error[i], self.ilc_u[i] = error, u
        self.ilc_index = (i + 1) % self.ilc_error.size
        return u

    def step(self, error_deg: float, t_s: float, on: bool = True) -> float:
        jcost = self.ts_s * error_deg * error_deg
        u, integral = 0.0, 0.0
        if on:
            if not self.was_on:
                self._enable()
            if self.settings.controller == "pid-es":
                self.gains = self._es_gains(jcost, t_s)
            gains = tuple(self.gains[g] for g in GAINS)
            u, integral = lab_pid(error_deg, self.u_history[-1], self.u_history[-2], self.integral, self.ts_s, gains)
            if self.settings.controller == "pid-ilc":
                u = self._ilc(error_deg, u)
        self.was_on = on
        self.last_jcost = jcost
        self.integral = integral
        self.u_history = [self.u_history[-1], min(max(u, -U_LIMIT), U_LIMIT)]
        return self.u_history[-1]

    def pw_us(self, u: float) -> tuple[float, float]:
        s = self.settings
        return lab_pw_us(u, s.pw_min_q_us, s.pw_min_h_us, s.co_activation)


def replay_offline(log, loop_hz: float | None = None) -> dict:
    """Run the logged error sequence (what each loop pass read) through ``LabController`` with the log's
    settings (``loop_hz``: another Ts to try), its own state carried from pass to pass, and compare with the
    logged u and delivered PW on the passes with the controller on: max and median |u difference|, the
    fraction of passes within 1e-6, max |PW difference| (us); PID-ES also the largest |difference| of the tuned
    gains and of their integrators from the logged ones (``pid_lists``, ``esc_lists``), but on the last pass on,
    whose logged values the settings event that switched the controller off overwrote (``Kp_vector[-1] = Kp``)."""
    settings = LabSettings.from_log(log)
    if loop_hz is not None:
        settings = replace(settings, loop_hz=loop_hz)
    ctrl = LabController(settings)
    u, gains, hats = [], [], []
    for e, t, on in zip(log.loop_error_deg(), log.loop_t_s, log.on):
        u.append(ctrl.step(e, t, bool(on)))
        gains.append([ctrl.gains[g] for g in GAINS])
        hats.append([ctrl.hats[g] for g in GAINS])
    u = np.array(u)
    pw = np.array([ctrl.pw_us(x) for x in u])
    pw_q, pw_h = log.delivered_pw_us()
    on = log.on
    du = np.abs(u - log.u)[on]
    dpw = np.maximum(np.abs(pw[on, 0] - pw_q[on]) * (log.current_q_ma[on] > 0),
                     np.abs(pw[on, 1] - pw_h[on]) * (log.current_h_ma[on] > 0))
    out = {"u": u, "max_abs_u_diff": float(du.max()), "median_abs_u_diff": float(np.median(du)),
           "fraction_within_1e-6": float(np.mean(du <= 1e-6)), "max_abs_pw_diff_us": float(dpw.max())}
    if settings.controller == "pid-es":
        logged_gains = np.column_stack([log.kp, log.ki, log.kd])
        logged_hats = np.column_stack([log.es_hat[g] for g in GAINS])
        kept = on.copy()
        kept[np.flatnonzero(on)[-1]] = False
        out["max_abs_gain_diff"] = float(np.abs(np.array(gains) - logged_gains)[kept].max())
        out["max_abs_es_hat_diff"] = float(np.abs(np.array(hats) - logged_hats)[kept].max())
    return out


def settled_settings(log) -> tuple[LabSettings, dict]:
    """The log's settings with the Ts that reproduces its logged u best (``replay_offline``), among the loop's
    measured rate and the rates of the lab's code (``LAB_LOOP_HZ``): the data settle it, not the code's
    version; and that replay's agreement."""
    settings = LabSettings.from_log(log)
    trials = {hz: replay_offline(log, hz) for hz in sorted({settings.loop_hz, *LAB_LOOP_HZ})}
    best = min(trials, key=lambda hz: (trials[hz]["max_abs_u_diff"], hz != settings.loop_hz))
    return replace(settings, loop_hz=best), trials[best]
