"""Recipe overrides: a mapping given on the command line replaces the recipe's mapping."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.data.config import RecordConfig
from guardian_policy.utils.recipes import RecipeError, parse_recipe

REPO = Path(__file__).resolve().parents[1]
EXPERT = str(REPO / "recipes" / "record_canyon_expert.yaml")

names = st.sampled_from(["preferred_clearance", "clearance", "k_bank", "wall_margin"])
values = st.floats(1.0, 100.0, allow_nan=False).map(lambda v: round(v, 3))


@settings(max_examples=25, deadline=None)
@given(st.dictionaries(names, values, max_size=3))
def test_a_mapping_override_is_the_whole_value(kwargs):
    """``--pilot.kwargs=M`` gives exactly M, whatever the recipe holds (draccus would merge)."""
    assert yaml.safe_load(Path(EXPERT).read_text())["pilot"]["kwargs"]  # the recipe sets some
    flow = "{" + ", ".join(f"{k}: {v}" for k, v in kwargs.items()) + "}"
    cfg = parse_recipe(RecordConfig, [EXPERT, f"--pilot.kwargs={flow}"])
    assert cfg.pilot.kwargs == kwargs


def test_other_overrides_and_the_rest_of_the_recipe_are_unchanged(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    plain = parse_recipe(RecordConfig, [EXPERT, "--episodes=3"])
    emptied = parse_recipe(RecordConfig, [EXPERT, "--episodes=3", "--pilot.kwargs={}"])
    assert plain.pilot.kwargs == {"preferred_clearance": 40.0} and emptied.pilot.kwargs == {}
    assert dataclasses.replace(emptied, pilot=plain.pilot) == plain
    with pytest.raises(RecipeError, match="record_canyon_expert.yaml"):
        parse_recipe(RecordConfig, [EXPERT, "--pilot.kwargs={}", "--episodes=many"])
    assert list(tmp_path.iterdir()) == []  # the trimmed copy of the recipe is gone, error or not
