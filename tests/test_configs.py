"""Each committed model is one command from one config file: ``train.py --config configs/X.yml --seed K`` parses
to the options its JSON records (where it was made in one run), and every committed family has a model card."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "results" / "models"
WHERE = ("out_dir", "tb_dir", "name")  # where a run wrote its files, not how it trained


def _parse(argv: list[str]):
    import train

    return vars(train.parse_args(argv))


@pytest.mark.parametrize("config", sorted((ROOT / "configs").glob("*.yml")), ids=lambda p: p.stem)
def test_a_config_is_the_command_each_committed_model_records(config, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["train.py"])
    name = _parse(["--config", str(config)])["name"]
    stem = name.replace("_seed0", "") if "_seed" in name else name
    records = sorted(MODELS.glob(f"{stem}_seed*.json")) or [MODELS / f"{stem}.json"]
    assert records and records[0].is_file(), f"{config.name}: no committed model {stem}"
    for record in records:
        recorded = json.loads(record.read_text(encoding="utf-8"))
        assert "init_from" not in recorded, f"{record.name} continues another run: no one config makes it"
        ours = _parse(["--config", str(config), "--seed", str(recorded["seed"])])
        theirs = _parse(shlex.split(recorded["command"])[2:])
        assert {k: v for k, v in ours.items() if k not in WHERE} == {k: v for k, v in theirs.items() if k not in WHERE}
        assert ours["name"] == record.stem


def test_config_options_are_checked_and_the_command_line_wins(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", ["train.py"])
    assert _parse(["--config", str(ROOT / "configs" / "ppo_int.yml"), "--timesteps", "2048"])["timesteps"] == 2048
    bad = tmp_path / "bad.yml"
    for text, message in (("algo: ppo\ntimestep: 5\n", "unknown option 'timestep'"), ("- a\n", "not a mapping"),
                          ("algo: [\n", "cannot read it")):
        bad.write_text(text, encoding="utf-8")
        with pytest.raises(SystemExit) as stop:
            _parse(["--config", str(bad)])
        assert stop.value.code == 2 and message in capsys.readouterr().err


def test_every_committed_family_has_a_model_card_naming_how_it_was_made():
    from lab.agents.model_cards import FAMILIES, TRACK

    for stem, config in [*FAMILIES.values(), *TRACK.values()]:
        card = (MODELS / f"{stem}.md").read_text(encoding="utf-8")
        assert card.startswith("---\nlibrary_name: stable-baselines3")
        assert (f"--config {config}" in card) if config else ("chain of runs" in card)
