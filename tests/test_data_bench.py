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
