"""Where the trained controllers are: the model stems of each task and the training seeds found of a stem.

A model is ``<stem>_seed{K}.zip`` (with its train.py JSON config beside it) per training seed K, in a models
folder (``results/models``); ``agents.sb3.SB3Policy`` loads one.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

# the repetitive task's models, by controller: SAC-res is SAC acting as a correction of the oracle's feedforward
# (agents/residual.py); PPO-int is PPO from scratch with the tracking error and its integral observed
# (agents.wrappers.IntegralFeedbackPW); all trained on the quadriceps only, with fatigue, Fcm drawn
REPETITIVE_MODELS = {"SAC": "sac_repetitive_fatigue_random", "PPO": "ppo_repetitive_fatigue_random",
                     "SAC-res": "sac_residual_repetitive_fatigue_random",
                     "PPO-int": "ppo_integral_repetitive_fatigue_random"}


def model_files(models_dir: Path, stem: str) -> list[tuple[int, Path]]:
    """(training seed, model) of every model of ``stem`` in ``models_dir``, by seed: ``<stem>_seed{K}.zip``,
    and a ``<stem>.zip`` of the earlier naming under the seed its JSON config records (where no
    ``_seed`` file of that seed is there)."""
    found: dict[int, Path] = {}
    legacy = models_dir / f"{stem}.zip"
    if legacy.exists():
        config = legacy.with_suffix(".json")
        found[int(json.loads(config.read_text(encoding="utf-8")).get("seed", 0)) if config.exists() else 0] = legacy
    for path in models_dir.glob(f"{stem}_seed*.zip"):
        match = re.fullmatch(rf"{re.escape(stem)}_seed(\d+)", path.stem)
        if match:
            found[int(match.group(1))] = path
    return sorted(found.items())
