"""Optimal stimulation synthesis (Benoussaad et al. 2015, Sects. 2.2-2.3): strategies 1-3, the
reduced system, Table 2 in silico, and receding-horizon re-synthesis (MPC)."""

from fes_gym.synthesis.problem import HAMSTRINGS, QUADRICEPS, PatternModel
from fes_gym.synthesis.strategies import (
    STRATEGIES,
    WEIGHTED_STRATEGIES,
    WEIGHTINGS,
    SynthesisFailed,
    SynthesisResult,
    Weights,
    optimal_reference,
    pattern_criteria,
    reduced,
    replay,
    strategy1,
    strategy2,
    strategy3,
    synthesize_tracking,
    write_pattern,
)

__all__ = [
    "HAMSTRINGS", "QUADRICEPS", "PatternModel", "STRATEGIES", "WEIGHTED_STRATEGIES", "WEIGHTINGS", "SynthesisFailed",
    "SynthesisResult", "Weights", "optimal_reference", "pattern_criteria", "reduced", "replay", "strategy1",
    "strategy2", "strategy3", "synthesize_tracking", "write_pattern",
]
