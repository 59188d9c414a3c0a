"""``python -m lab.agents.model_cards``: one model card per committed family of models in results/models/,
written as huggingface_sb3 writes a README (YAML front matter with the evaluation, the agent, how to load it,
how it was trained, its hyperparameters), from the models' own JSON records and ``results/evaluation.json``
(``python evaluate.py``). Nothing is uploaded: the cards sit beside the models."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from fes_gym.cli.common import ArgumentParser, Outputs, input_folder, run

ROOT = Path(__file__).resolve().parents[2]
# policy label of evaluate.py -> (model stem, config file that makes each seed, or why there is none)
FAMILIES = {
    "SAC": ("sac_repetitive_fatigue_random", "configs/sac.yml"),
    "PPO-int": ("ppo_integral_repetitive_fatigue_random", "configs/ppo_int.yml"),
    "PPO": ("ppo_repetitive_fatigue_random", "configs/ppo.yml"),
    "SAC-res": ("sac_residual_repetitive_fatigue_random", None),
}
TRACK = {"SAC": ("sac_track_S6L", "configs/sac_track.yml"), "PPO": ("ppo_track_S6L", "configs/ppo_track.yml")}


def _records(models_dir: Path, stem: str) -> list[dict]:
    paths = sorted(models_dir.glob(f"{stem}_seed*.json")) or [models_dir / f"{stem}.json"]
    return [json.loads(p.read_text(encoding="utf-8")) for p in paths if p.is_file()]


def card(label: str, stem: str, config: str | None, records: list[dict], evaluation: dict, task: str) -> str:
    algo = records[0]["algo"].upper()
    steps = [r["timesteps_done"] for r in records]
    minutes = [r["wall_time_s"] / 60 for r in records]
    made = (f"`python train.py --config {config} --seed K --out-dir results/models` (one command a seed, from "
            f"scratch)" if config else "a chain of runs, each continuing the last (its `init_from` record in each "
            "JSON); no single config reproduces it yet")
    if task == "repetitive":
        agg = evaluation["aggregates"][label]
        legs = {name.removeprefix("repetitive_fatigue_"): sc["policies"][label]["nrmsd_pct_iqm"] / sc["policies"]
                ["oracle"]["nrmsd_pct"] for name, sc in evaluation["scenarios"].items()
                if name.startswith("repetitive_fatigue_")}
        result = (f"NRMSD / the open-loop oracle's, IQM over {agg['runs']} seeds and {agg['legs']} legs: "
                  f"**{agg['ratio_iqm']:.2f}** [{agg['ratio_ci95'][0]:.2f}, {agg['ratio_ci95'][1]:.2f}] (95 %); "
                  "per leg (IQM over seeds): " + ", ".join(f"{leg} {r:.2f}" for leg, r in legs.items()))
        value = agg["ratio_iqm"]
    else:
        track = evaluation["scenarios"]["track_S6L"]["policies"][label]
        result = f"NRMSD on the track task of S6L: **{track['nrmsd_pct_iqm']:.2f} %** (one seed)"
        value = track["nrmsd_pct_iqm"]
    hyper = "\n".join(f"- {k}: {v}" for k, v in sorted(records[0].get("hyperparameters", {}).items()))
    return f"""---
library_name: stable-baselines3
tags: [KneeFES-v0, reinforcement-learning, stable-baselines3, functional-electrical-stimulation]
model-index:
- name: {label}
  results:
  - task: {{type: reinforcement-learning}}
    dataset: {{name: KneeFES-v0 {task}, type: KneeFES-v0}}
    metrics: [{{type: {"nrmsd_ratio_to_oracle_iqm" if task == "repetitive" else "nrmsd_pct"}, value: {value:.4f}}}]
---
# **{algo}** agent ({label}) playing **KneeFES-v0** ({task})

Models `{stem}_seed{{K}}.zip` in this folder ({len(records)} training seed{"s" if len(records) > 1 else ""}), each
the best of its run's periodic evaluations. Written by `python -m lab.agents.model_cards` from the models' JSON
records and `results/evaluation.json` (`python evaluate.py`).

## Usage
```python
from agents.sb3 import SB3Policy          # re-applies the wrapper the model was trained in
policy = SB3Policy("results/models/{stem}{"_seed0" if len(records) > 1 else ""}.zip")
```

## Training
Made by {made}. Env steps per seed: {min(steps)}-{max(steps)}; wall time {min(minutes):.0f}-{max(minutes):.0f} min
(2-core machine). Env keywords: `{json.dumps(records[0].get("env_kwargs", {}))}`.

## Evaluation
{result}.

## Hyperparameters
{hyper}
"""


def _main(argv: list[str] | None) -> int:
    ap = ArgumentParser(prog="python -m lab.agents.model_cards", description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=ROOT / "results" / "models")
    ap.add_argument("--evaluation", type=Path, default=ROOT / "results" / "evaluation.json")
    args = ap.parse_args(argv)
    input_folder(args.models, "--models")  # a typo: an error, not a run that writes no card
    evaluation = json.loads(args.evaluation.read_text(encoding="utf-8"))
    with Outputs(inputs=[args.evaluation]) as out:
        for task, families in (("repetitive", FAMILIES), ("track", TRACK)):
            for label, (stem, config) in families.items():
                records = _records(args.models, stem)
                if records:
                    text = card(label, stem, config, records, evaluation, task)
                    out.file(args.models / f"{stem}.md", "--models").write_text(text, encoding="utf-8")
                    print(f"{args.models / (stem + '.md')}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(_main, argv, prog="python -m lab.agents.model_cards")


if __name__ == "__main__":
    sys.exit(main())
