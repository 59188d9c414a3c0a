"""Aggregates over training seeds and legs, with the ``rliable`` library (Agarwal et al. 2021, NeurIPS,
arXiv:2108.13264): the interquartile mean (IQM) and its 95 % stratified-bootstrap interval, the probability
of improvement, and performance profiles.

A score matrix is ``runs x tasks``: the runs of a controller (training seeds, or seeds x noise draws) on
each task (a leg's repetitive task with fatigue). Every score here is an NRMSD ratio to the open-loop
oracle's on that task, so *lower is better*; rliable's functions assume higher is better, and this module
turns them round (a run improves on another where its ratio is lower). The bootstrap resamples runs within
each task (stratified), so an interval says how much the aggregate depends on which seeds were drawn; one
run gives a zero-width interval (nothing to resample).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

BOOTSTRAP_REPS = 2000  # rliable's default for profiles; the intervals move by < 0.01 between 2000 and 50,000
BOOTSTRAP_SEED = 0  # the same resamples on every run: the report is reproducible
CONFIDENCE = 0.95


def _intervals(score_dict: dict, func) -> tuple[dict, dict]:
    """rliable's stratified bootstrap (percentile intervals) with this module's reps, coverage and seed.
    rliable 1.2 draws its resamples from NumPy's global generator (``np.random.choice``, whatever
    ``random_state`` says), so that generator is seeded here and given back its state afterwards."""
    import warnings

    from rliable import library

    state = np.random.get_state()
    np.random.seed(BOOTSTRAP_SEED)
    try:
        with warnings.catch_warnings():  # arch: "random_state is deprecated", the argument rliable passes it
            warnings.simplefilter("ignore", FutureWarning)
            return library.get_interval_estimates(score_dict, func, reps=BOOTSTRAP_REPS,
                                                  confidence_interval_size=CONFIDENCE,
                                                  random_state=np.random.RandomState(BOOTSTRAP_SEED))
    finally:
        np.random.set_state(state)


def score_matrix(scores) -> np.ndarray:
    """``scores`` as a float ``runs x tasks`` matrix (a 1-D list: one task); refuses NaN and empty input."""
    out = np.asarray(scores, dtype=np.float64)
    out = out[:, None] if out.ndim == 1 else out
    if out.ndim != 2 or out.size == 0 or not np.all(np.isfinite(out)):
        raise ValueError(f"scores must be a non-empty finite runs x tasks matrix, got shape {out.shape}")
    return out


def iqm(scores) -> float:
    """Interquartile mean over all runs and tasks (rliable's ``aggregate_iqm``: a 25 % trimmed mean)."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(score_matrix(scores)))


def iqm_interval(scores) -> tuple[float, float, float]:
    """(IQM, lower, upper): the IQM and its 95 % stratified-bootstrap interval (runs resampled per task)."""
    from rliable import metrics

    m = score_matrix(scores)
    if m.shape[0] == 1:  # one run per task: nothing to resample
        value = iqm(m)
        return value, value, value
    point, interval = _intervals({"x": m}, lambda x: np.array([metrics.aggregate_iqm(x)]))
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def probability_of_improvement(scores_x, scores_y) -> float:
    """P(a run of X has a lower ratio than a run of Y on the same task), averaged over tasks (rliable's
    Mann-Whitney form, ties counted one half)."""
    from rliable import metrics

    x, y = score_matrix(scores_x), score_matrix(scores_y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"probability of improvement needs the same tasks: {x.shape[1]} and {y.shape[1]}")
    return float(metrics.probability_of_improvement(-x, -y))


def performance_profiles(score_dict: Mapping[str, object], taus) -> tuple[dict, dict]:
    """Per controller, the fraction of runs x tasks with a ratio <= tau for each tau, and its 95 %
    stratified-bootstrap band (2 x len(taus)); a controller with one run per task gets a zero-width band."""
    taus = np.asarray(taus, dtype=np.float64)

    def fraction_below(scores):
        return np.array([np.mean(scores <= tau) for tau in taus])

    profiles, bands = {}, {}
    for name, scores in score_dict.items():
        m = score_matrix(scores)
        if m.shape[0] == 1:
            profiles[name] = fraction_below(m)
            bands[name] = np.vstack([profiles[name], profiles[name]])
            continue
        point, interval = _intervals({name: m}, fraction_below)
        profiles[name], bands[name] = point[name], interval[name]
    return profiles, bands
