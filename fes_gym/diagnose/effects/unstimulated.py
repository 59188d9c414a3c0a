"""unstimulated_movement (SPEC §6, flagged): the leg moves with no stimulation in a way the unstimulated leg
cannot, a voluntary movement (an incomplete injury) or a spasm.

Not fitted: found on the recording itself before the fit, in the stretches with no pulse on either muscle from
``RELAXED_S`` after the last one (the muscle's force has died away). There the passive leg only
swings about its rest and decays (``fes_gym.swings``): each half-cycle of a free swing, from one turning point of
the smoothed angle to the next, ends nearer its rest than it started, and a leg that is still stays still. A
half-cycle that takes it farther from rest than it started by more than ``MOVE_MIN_DEG`` and ``MOVE_NOISE_RATIO`` x
the rest noise is a movement of the person's own (away from rest is against gravity for a hanging leg). It, and the
swing it leaves until the leg is back near rest, are left out of every fit (NaN in the cleaned angle), and reported
with their count, seconds, largest excursion from rest and first time; never named as the physics left out.
"""

from __future__ import annotations

import math

import numpy as np

from fes_gym.diagnose.effects.base import FLAGGED, Effect, TruthInputs
from fes_gym.diagnose.signals import lowpass
from fes_gym.io import Protocol, true_runs
from fes_gym.noise import measure_rest_noise, noise_floor_deg

# a movement is looked for from this long after the last pulse: the muscle's force has then fallen below 1 % of
# what it held (after a 420 us burst the legs' activation still holds 20 % at 1 s, the rests' SETTLE_S, and 4 % at
# 1.5 s: enough to pull a light-damped swing's half-cycle away from rest by several degrees)
RELAXED_S = 2.0
SMOOTH_HZ = 3.0  # the angle is read low-passed: a knee's free swing (about 1 Hz) passes, most sensor noise not
# a half-cycle counts as a movement when it ends this much farther from rest than it started: far above the
# sensor's noise and the small irregularities of a real knee's free swing (its stiffness and damping are not linear
# in the amplitude, and its rest is read to a degree or so), below the 5-15 deg of a spasm or a voluntary kick ...
MOVE_MIN_DEG = 3.0
# ... and by 6x the rest noise's RMS (a noisy sensor raises the bar): the smoothed angle's noise is below that RMS,
# and two of its samples differ by 6x it (4.2 sigma of a difference) about once in 10^5 half-cycles
MOVE_NOISE_RATIO = 6.0
TURN_NOISE_RATIO = 4.0  # a turning point counts once the angle has turned back by 4x the rest noise ...
TURN_MIN_DEG = 0.5  # ... and by at least this: the smoothed noise's wiggles are no half-cycles
STILL_DEG_S = 5.0  # slower than this the smoothed leg is still (its noise moves it at about 1-2 deg/s); where it
# rests is the median angle of its still relaxed samples: a rest's own when it is still this long once relaxed,
# else the whole recording's (a short rest still swinging shows too few turning points to centre them)
OWN_REST_S = 1.0
HALT_S = 0.3  # still this long, the leg has stopped: a swing's turning point is still for a fraction of this
MARGIN_S = 0.1  # a flagged stretch is widened by this on each side: the smoothed onset trails the movement's start
# the generator's movement: placed this long after RELAXED_S and before the rest's end
PLACE_MARGIN_S = 0.2
MIN_PLACED_S = 0.5  # a protocol whose longest rest leaves less than this for the movement cannot hold one


def _turning_points(y: np.ndarray, turn_deg: float) -> list[int]:
    """The run's first sample, then each extreme that ``y`` turns back from by more than ``turn_deg``, then the
    last extreme reached (the run may end before the angle turns back from it)."""
    turns, extreme, direction = [0], 0, 0
    for i in range(1, y.size):
        if direction == 0:
            if abs(y[i] - y[0]) > turn_deg:
                direction, extreme = (1 if y[i] > y[0] else -1), i
        elif direction * (y[i] - y[extreme]) > 0:
            extreme = i
        elif direction * (y[extreme] - y[i]) > turn_deg:
            turns.append(extreme)
            direction, extreme = -direction, i
    if extreme != turns[-1]:
        turns.append(extreme)
    return turns


def _still(t_s: np.ndarray, y: np.ndarray, relaxed: np.ndarray) -> np.ndarray:
    """The relaxed samples where the smoothed leg is still (a swing is still only at its turning points, on both
    sides of its rest; a movement away and back mostly moves)."""
    return relaxed & (np.abs(np.gradient(y, t_s)) < STILL_DEG_S)


def _movements(t_s: np.ndarray, y: np.ndarray, relaxed_from_s: float, rest_deg: float, turn_deg: float,
               move_deg: float) -> list[tuple[float, float, float]]:
    """(start_s, end_s, largest excursion from rest deg) of each movement in one run without pulses (``y``
    smoothed): a half-cycle that, once the muscle has relaxed, takes the leg farther from its rest than where it
    started by more than ``move_deg`` (a free swing only comes closer each half-cycle, and a still leg stays
    still), with the half-cycles after it until one ends within ``move_deg`` of rest. The rest is this run's own
    where it is still ``OWN_REST_S`` once relaxed, else ``rest_deg`` (the recording's)."""
    relaxed = t_s >= relaxed_from_s
    if not relaxed.any():
        return []
    still = _still(t_s, y, relaxed)
    if still.sum() * (t_s[-1] - t_s[0]) / max(t_s.size - 1, 1) >= OWN_REST_S:  # this rest's own (a drift moves it)
        rest_deg = float(np.median(y[still]))
    # where the leg has been still a while counts as a turning point too: from there a passive leg only goes back
    # toward rest (a rest reached without overshoot and a movement on the same way are one half-cycle otherwise)
    slow = np.abs(np.gradient(y, t_s)) < STILL_DEG_S
    halts = [i1 - 1 for i0, i1 in true_runs(slow) if t_s[i1 - 1] - t_s[i0] >= HALT_S]
    turns = sorted(set(_turning_points(y, turn_deg)) | set(halts))
    out: list[tuple[float, float, float]] = []
    event: list[float] | None = None
    swing_deg = None  # the previous half-cycle's peak-to-peak: a free swing's shrink, whatever centre it swings about
    for a, b in zip(turns[:-1], turns[1:]):
        away = np.abs(y[a:b + 1] - rest_deg)
        # farther from rest than it started, and (after a first half-cycle) a wider swing than the one before: a leg
        # swinging out after a long stimulation swings about a centre its fading tone still holds off the rest
        grows = swing_deg is None or abs(y[b] - y[a]) > swing_deg + move_deg
        swing_deg = abs(y[b] - y[a])
        beyond = np.flatnonzero(away > away[0] + move_deg) if grows else np.zeros(0, int)
        # where it set off and where it got to (a run's last turning point is its highest or lowest sample after
        # the one before, however long the leg has been still there)
        onset = a + int(np.flatnonzero(np.abs(y[a:b + 1] - y[a]) <= turn_deg)[-1])
        arrival = a + int(np.flatnonzero(np.abs(y[a:b + 1] - y[b]) <= turn_deg)[0])
        if event is None and beyond.size and t_s[a + beyond[0]] >= relaxed_from_s:
            event = [float(t_s[onset]), float(t_s[arrival]), float(away.max())]
        elif event is not None:
            event[1], event[2] = float(t_s[arrival]), max(event[2], float(away.max()))
        if event is not None and away[-1] <= move_deg:  # back at rest: the movement and its swing are over
            out.append(tuple(event))
            event = None
    if event is not None:
        out.append(tuple(event))
    return out


class UnstimulatedMovement(Effect):
    name = "unstimulated_movement"
    kind = FLAGGED
    fitted = False
    names = ()
    lower = upper = grid = ()
    benchmark_part = 4  # after every part the committed benchmark draws: their seeds stay as they were
    forms = ("extension", "flexion")
    protocol_rest_s = (4.0, 8.0)  # a movement is looked for from RELAXED_S after a burst: rests must be longer
    short = "unstimulated"
    size_unit = "largest excursion (deg)"

    def clean(self, t_s: np.ndarray, measured_deg: np.ndarray, pw_q_us: np.ndarray, pw_h_us: np.ndarray,
              rest_deg: float | None = None) -> tuple[np.ndarray, dict[str, float] | None]:
        """The recording with its unstimulated movements set to NaN (left out of every fit), and what was found
        (None when nothing). The rest is read off the recording's own still samples (``rest_deg`` unused)."""
        t = np.asarray(t_s, float)
        pw_q, pw_h = np.asarray(pw_q_us, float), np.asarray(pw_h_us, float)
        stimulated = (pw_q > 0) | (pw_h > 0)
        fs_hz = (t.size - 1) / (t[-1] - t[0])
        # the rests' noise without looking for free swings first (the costly part): a piece that still swings is
        # left out by its RMS, and this floor only scales thresholds that MOVE_MIN_DEG mostly sets
        rest = measure_rest_noise(Protocol(t, pw_q, pw_h, measured_deg), swings=[[]])
        noise_deg = rest.rms_deg if rest else noise_floor_deg(measured_deg)
        turn_deg = max(TURN_MIN_DEG, TURN_NOISE_RATIO * noise_deg)
        move_deg = max(MOVE_MIN_DEG, MOVE_NOISE_RATIO * noise_deg)
        smooth = lowpass(measured_deg, fs_hz, SMOOTH_HZ)
        runs = [(i0, i1, (t[i0 - 1] if i0 > 0 else -math.inf) + RELAXED_S) for i0, i1 in true_runs(~stimulated)]
        relaxed = np.zeros(t.size, bool)
        for i0, i1, relaxed_from_s in runs:
            relaxed[i0:i1] = t[i0:i1] >= relaxed_from_s
        still = _still(t, smooth, relaxed)
        if not still.any():
            return measured_deg, None  # the leg is never still relaxed: no rest to move away from
        rest_deg = float(np.median(smooth[still]))
        found = []
        for i0, i1, relaxed_from_s in runs:
            found += _movements(t[i0:i1], smooth[i0:i1], relaxed_from_s, rest_deg, turn_deg, move_deg)
        if not found:
            return measured_deg, None
        left_out = np.zeros(t.size, bool)
        for start_s, end_s, _ in found:
            left_out |= (t >= start_s - MARGIN_S) & (t <= end_s + MARGIN_S) & ~stimulated
        out = np.where(left_out, np.nan, measured_deg)
        return out, {"count": float(len(found)), "flagged_s": float(left_out.sum() / fs_hz),
                     "largest_deg": max(size for _, _, size in found), "first_at_s": found[0][0]}

    def muscle(self, p, hamstrings_stimulated: bool) -> None:
        return None

    def words(self, params: dict[str, float]) -> str:
        return (f" With no stimulation the leg moves as the unstimulated leg cannot ({params['count']:.0f} time(s), "
                f"{params['flagged_s']:.1f} s in all, the first at {params['first_at_s']:.1f} s, up to "
                f"{params['largest_deg']:.1f} deg): taken as a voluntary movement or a spasm, and left out of the fit.")

    def draw(self, rng, form: str) -> dict:
        return {"effect": self.name, "form": form, "size_deg": rng.uniform(5.0, 15.0),
                "duration_s": rng.uniform(1.0, 3.0)}

    def truth(self, t: TruthInputs, e: dict, leg) -> None:
        """A smooth bump (a raised cosine) of ``size_deg`` away from rest in the protocol's longest rest, once the
        muscle has relaxed; as long as drawn, or as the rest allows (a protocol without a rest of about 3 s cannot
        hold one). The leg really moves: the sensor sees it filtered and noisy."""
        if t.stimulated is None:
            raise ValueError("an unstimulated movement needs the protocol's stimulation (TruthInputs.stimulated)")
        stimulated = t.stimulated
        sign = -1.0 if e["form"] == "extension" else 1.0  # extension lowers the knee angle

        def movement(t_s, rng):
            i0, i1 = max(true_runs(~stimulated), key=lambda r: r[1] - r[0])
            room_s = ((t_s[i0 - 1] if i0 > 0 else t_s[0]) + RELAXED_S + PLACE_MARGIN_S, t_s[i1 - 1] - PLACE_MARGIN_S)
            length_s = min(e["duration_s"], room_s[1] - room_s[0])
            if length_s < MIN_PLACED_S:
                raise ValueError(f"no rest long enough for an unstimulated movement (the longest: "
                                 f"{t_s[i1 - 1] - t_s[i0]:.1f} s)")
            start_s = 0.5 * (room_s[0] + room_s[1] - length_s)  # mid-rest: the release's swing has had time to die
            e["at_s"], e["length_s"] = float(start_s), float(length_s)
            phase = np.clip((t_s - start_s) / length_s, 0.0, 1.0)
            return sign * e["size_deg"] * 0.5 * (1.0 - np.cos(2.0 * math.pi * phase))

        t.sensor_deg.append(movement)

    def truth_size(self, e: dict, info: dict) -> float:
        return e["size_deg"]

    def fitted_size(self, p, min_angle_deg, leg) -> float:
        return p["largest_deg"]
