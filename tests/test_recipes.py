"""Recipe overrides: a mapping given on the command line replaces the recipe's mapping."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.recording.config import RecordConfig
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


def _seed_table() -> list[tuple[int, int, str]]:
    """The rows ``first .. last  use`` of the seeds table in the training config's docstring."""
    import re

    import guardian_policy.training.config as training_config

    rows = []
    for line in training_config.__doc__.splitlines():
        m = re.match(r"^(\d+) \.\. (\d+) +(\S.*)$", line)
        if m:
            rows.append((int(m[1]), int(m[2]), m[3]))
    return rows


def test_the_seeds_table_and_the_reserved_ranges_agree():
    """Every range an experiment env reserves is a row of the documented table, named after
    its env and use, and every row of an env's recordings, validation, tuning of its expert or
    model identification is reserved (the experiment's own threshold tuning is not)."""
    from guardian_policy.envs import registered_envs

    table = _seed_table()
    assert len(table) >= 12
    # the package's own envs (a test may have registered one of a user's beside them)
    for env in [e for e in registered_envs().values() if e.env_id.startswith("guardian_policy/")]:
        reserved = {(first, last) for first, last, _ in env.reserved_seeds}
        for first, last, use in env.reserved_seeds:
            assert any(r[:2] == (first, last) and r[2].startswith(f"{env.name} {use}")
                       for r in table), (env.name, first, last, use)
        for first, last, text in table:
            if text.startswith(env.name) and "threshold tuning" not in text:
                assert (first, last) in reserved, (env.name, first, last, text)


def _flying_recipes() -> list[tuple[str, str]]:
    """(name, ``"recording"`` or ``"training"``) of the recipes that fly seeds of a reserved
    use (the experiment's check their own seeds at parse)."""
    kinds = []
    for path in sorted((REPO / "recipes").glob("*.yaml")):
        raw = yaml.safe_load(path.read_text())
        if {"episodes", "seed", "env"} <= raw.keys():
            kinds.append((path.name, "recording"))
        elif {"eval", "steps"} <= raw.keys():
            kinds.append((path.name, "training"))
    return kinds


@pytest.mark.parametrize(("recipe", "kind"), _flying_recipes())
def test_every_recipe_flies_seeds_of_its_reserved_use(recipe, kind):
    """A recording recipe's episodes lie in its env's demonstration (or DAgger) range and a
    training recipe's validation flights in its env's validation range, so no recipe flies
    the held-out seeds or another use's."""
    from guardian_policy.envs import env_spec

    raw = yaml.safe_load((REPO / "recipes" / recipe).read_text())
    if kind == "recording":
        env, first, n = env_spec(raw["env"]["id"]), raw["seed"], raw["episodes"]
        augment = raw.get("augment") or {}
        want = "DAgger" if augment.get("mode") == "policy" else (
            "expert demonstration" if raw["pilot"]["name"] == "expert" else "pilot demonstration")
    else:
        env, first, n = env_spec(raw["eval"]["env_id"]), raw["eval"]["first_seed"], raw["eval"]["episodes"]
        want = "validation"
    ranges = [(lo, hi) for lo, hi, use in env.reserved_seeds if use == want]
    assert ranges and any(lo <= first and first + n - 1 <= hi for lo, hi in ranges), (
        recipe, first, n, want)
