"""Dataset cards: LeRobot's own card (Hub front matter: license, tags, task category) with
our description, for the shipped dataset and for what ``guardian-policy record`` writes."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from guardian_policy.data.card import LICENSE, TAGS, dataset_card
from guardian_policy.recording.record import run
from guardian_policy.recording.toy import toy_record_config

SMALL = Path(__file__).resolve().parents[1] / "datasets" / "canyon_expert_small"


def front_matter(card: str) -> dict:
    assert card.startswith("---\n")
    head, _, _ = card[4:].partition("\n---\n")
    return yaml.safe_load(head)


def check_card(card: str, env_tag: str) -> None:
    meta = front_matter(card)
    assert meta["license"] == LICENSE
    assert meta["task_categories"] == ["robotics"]
    assert meta["tags"][0] == "LeRobot" and set(TAGS) <= set(meta["tags"]) and env_tag in meta["tags"]
    assert meta["configs"] == [{"config_name": "default", "data_files": "data/*/*.parquet"}]
    assert "created using [LeRobot]" in card and "meta/info.json" in card  # LeRobot's template


def test_the_shipped_card_is_lerobots_written_from_the_dataset(monkeypatch) -> None:
    monkeypatch.chdir(SMALL.parents[1])  # the card names the root as it was recorded
    card = (SMALL / "README.md").read_text()
    check_card(card, "canyonrun")
    command = re.search(r"```bash\n(.*?)\n```", card).group(1)
    assert command.startswith("guardian-policy record recipes/record_canyon_expert.yaml")
    assert card == dataset_card(Path("datasets") / SMALL.name, command)
    assert "complementary_info.applied_action" in card and "`action.applied`" not in card


def test_record_writes_the_card(tmp_path) -> None:
    root = tmp_path / "toy"
    run(toy_record_config(str(root), episodes=2, max_steps=5, seed=0),
        command="guardian-policy record toy")
    card = (root / "README.md").read_text()
    check_card(card, "toyimage")
    assert "guardian-policy record toy" in card and "| 1 | 1 | 5 |" in card
