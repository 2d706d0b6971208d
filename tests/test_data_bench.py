"""The data benchmark runs end to end on the toy env (marked bench: not in the default run)."""

import pytest


@pytest.mark.bench
def test_bench_data_toy():
    from guardian_policy.bench.data import main

    fig = main(
        [
            "--toy",
            "--episodes=1",
            "--max-steps=20",
            "--env-steps=50",
            "--batches=3",
            "--workers",
            "0",
            "--batch=4",
            "--seq-len=8",
        ]
    )
    for key in (
        "env_pilot_frames_per_s",
        "record_frames_per_s",
        "load_workers0_samples_per_s",
        "train_step_s",
        "load_to_train_ratio",
    ):
        assert fig[key] > 0
    assert fig["env"] == "toy env + toy pilot"


def test_bench_data_records_what_the_expert_recipe_records():
    """The benchmark's CanyonRun recording comes from the package alone (an installed wheel
    has no recipes/) yet flies and writes what recipes/record_canyon_expert.yaml does."""
    from pathlib import Path

    from guardian_policy.bench.data import _record_config
    from guardian_policy.recording.record import parse_config

    recipe = Path(__file__).resolve().parents[1] / "recipes" / "record_canyon_expert.yaml"
    want = parse_config([str(recipe)])
    got = _record_config("/nonexistent/bench", 2, 600, True)
    want.dataset.root, want.episodes, want.max_steps, want.progress = "/nonexistent/bench", 2, 600, False
    want.dataset.repo_id = got.dataset.repo_id  # a name only; nothing reads it
    assert got == want
