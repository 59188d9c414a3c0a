"""One account of a session: the physics its trials' diagnoses name, read across the session (SPEC §8).

Each later trial is diagnosed on its own; the same leg within one hour cannot have two states that exclude each
other. So an effect (and muscle) named on two or more trials is judged across them, parameter by parameter,
on the 95 % intervals each trial's diagnosis gives:

- **constant**: no two trials' intervals are disjoint: one value can hold them all;
- **a course with the charge**: with three or more trials, a straight line in the quadriceps charge delivered
  before each trial (weighted least squares, weights from the intervals) passes through every trial's interval:
  a state that evolves with the stimulation delivered (a threshold that rises, a capacity that falls);
- otherwise **contradicted**: on some pair of trials the values exclude each other and no course with the
  charge holds them all.

What may evolve depends on the effect. The joint's and the muscles' constants (``LEG_CONSTANTS``: passive
stiffness, joint damping, the electromechanical delay) are one value for the session: any two trials that
exclude each other contradict them. What changes during a session (a muscle's capacity, its recruitment
threshold, its fatigue) may follow a course; two trials alone cannot test one, so two that differ each keep
their own.

An effect whose every parameter is constant or follows a course is a *session effect*, listed with its
parameters per trial. A contradicted one is withdrawn from every trial that named it: the data show that the
form fits each trial in its own way, not what the leg does, and it is never named as that leg's physiology. An
effect named on one trial alone stays that trial's own. Measurement effects (sensor zero, drift, outliers) are
states of one trial's recording and are not judged across trials.
"""

from __future__ import annotations

import math

import numpy as np

from fes_gym.diagnose.effects import MEASUREMENT

Z95 = 1.959964  # a 95 % interval is +- 1.96 sigma
CONSTANT, COURSE = "constant", "course with the charge"
MIN_COURSE_TRIALS = 3  # a line through two points always fits: a course needs a third trial to be tested
LEG_CONSTANTS = frozenset({"passive_stiffness", "joint_damping", "electromechanical_delay"})
UNTESTED = "differs between two trials (a course needs a third to be tested)"


def _key(effect: dict) -> tuple[str, str | None]:
    return effect["effect"], effect.get("muscle")


def _disjoint(a: list[float], b: list[float]) -> bool:
    return a[1] < b[0] or b[1] < a[0]


def _course(charge_mc: np.ndarray, value: np.ndarray, interval: np.ndarray) -> float | None:
    """The slope (per 100 mC) of a weighted line in the charge that passes through every interval, or None."""
    if charge_mc.size < MIN_COURSE_TRIALS or np.ptp(charge_mc) <= 0:
        return None
    sigma = np.maximum((interval[:, 1] - interval[:, 0]) / (2.0 * Z95), 1e-12)
    x = np.column_stack([np.ones_like(charge_mc), charge_mc / 100.0])
    coef = np.linalg.lstsq(x / sigma[:, None], value / sigma, rcond=None)[0]
    line = x @ coef
    return float(coef[1]) if bool(np.all((line >= interval[:, 0]) & (line <= interval[:, 1]))) else None


def _judge(members: list[tuple[dict, dict]], may_evolve: bool) -> tuple[dict[str, str], dict[str, float], list[str]]:
    """Per parameter with an interval on every member trial: constant, a course (with its slope; only where the
    effect ``may_evolve``), ``UNTESTED`` (an evolving effect on two trials that differ) or the reason it is
    contradicted."""
    names = [n for n in members[0][1]["intervals"] if all(n in e["intervals"] for _, e in members)]
    course, slope, why = {}, {}, []
    charge = np.array([row["charge_before_mc"] for row, _ in members], float)
    for name in names:
        iv = np.array([e["intervals"][name] for _, e in members], float)
        if not np.all(np.isfinite(iv)):
            continue
        pairs = [(a, b) for a in range(len(members)) for b in range(a + 1, len(members))
                 if _disjoint(iv[a], iv[b])]
        if not pairs:
            course[name] = CONSTANT
            continue
        if may_evolve and len(members) < MIN_COURSE_TRIALS:
            course[name] = UNTESTED
            continue
        value = np.array([e["parameters"][name] for _, e in members], float)
        s = _course(charge, value, iv) if may_evolve else None
        if s is not None:
            course[name], slope[name] = COURSE, s
            continue
        a, b = pairs[0]
        why.append(f"{name} {interval_text(iv[a])} on {members[a][0]['trial']} and {interval_text(iv[b])} on "
                   f"{members[b][0]['trial']} exclude each other"
                   + (", and no course with the charge delivered holds every trial's" if may_evolve
                      else " (a constant of the leg)"))
    return course, slope, why


def interval_text(interval) -> str:
    return f"[{interval[0]:.3g}, {interval[1]:.3g}]"


NONE_ENTRY = {"effect": "none", "parameters": {}, "explained_pct": 0.0, "ranges": {}, "intervals": {}}


def _without(effects: list[dict], key: tuple[str, str | None]) -> list[dict]:
    """A trial's effects with one withdrawn; 'none' leads where no physics remains (SPEC §6)."""
    kept = [e for e in effects if _key(e) != key]
    physics = [e for e in kept if e["effect"] != "none" and e.get("kind") != MEASUREMENT]
    rest = [e for e in kept if e["effect"] != "none" and e.get("kind") == MEASUREMENT]
    return physics + rest if physics else [dict(NONE_ENTRY)] + rest


def one_account(rows: list[dict]) -> tuple[list[dict], list[dict], list[dict]]:
    """The trials' rows with contradicted effects withdrawn (each such trial says so in ``withdrawn`` and its
    explanation), the session effects, and the withdrawn effects (module docstring). ``rows``: session.json's
    trials, in time order, each with ``effects`` (SPEC §6 entries with ``intervals``) and ``charge_before_mc``."""
    groups: dict[tuple[str, str | None], list[tuple[dict, dict]]] = {}
    for row in rows:
        for e in row["effects"]:
            if e["effect"] != "none" and e.get("kind") != MEASUREMENT:
                groups.setdefault(_key(e), []).append((row, e))
    rows = [dict(r) for r in rows]
    by_trial = {r["trial"]: r for r in rows}
    session_effects, withdrawn = [], []
    for key, members in groups.items():
        if len(members) < 2:
            continue
        course, slope, why = _judge(members, key[0] not in LEG_CONSTANTS)
        if not why and (not course or UNTESTED in course.values()):  # nothing to judge them by, or untested:
            continue  # each trial keeps its own
        entry = {"effect": key[0], **({"muscle": key[1]} if key[1] else {}),
                 "trials": [row["trial"] for row, _ in members],
                 "parameters_per_trial": {row["trial"]: e["parameters"] for row, e in members},
                 "intervals_per_trial": {row["trial"]: e["intervals"] for row, e in members},
                 "ranges": members[0][1]["ranges"]}
        if why:
            reason = "; ".join(why)
            withdrawn.append({**entry, "why": reason})
            for row, _ in members:
                r = by_trial[row["trial"]]
                r["effects"] = _without(r["effects"], key)
                r["withdrawn"] = [*r.get("withdrawn", []), {"effect": key[0], "muscle": key[1], "why": reason}]
                r["explanation"] = (r["explanation"] + f" Withdrawn for the session: {key[0]}"
                                    + (f" ({key[1]})" if key[1] else "") + f", since {reason}: the same leg within "
                                    "the session contradicts it, so it is not named as its physiology.")
        else:
            session_effects.append({**entry, "course": course,
                                    "slope_per_100_mc": {n: round(v, 6) for n, v in slope.items()
                                                         if math.isfinite(v)}})
    return rows, session_effects, withdrawn
