"""``train --resume`` after a kill that cut ``metrics.jsonl``'s last line: the cut line is
dropped with a warning and the run continues; a damaged line elsewhere is an error that
names the file and the line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_training import TINY, kill_training_after, losses

from guardian_policy.training.loop import truncate_metrics
from guardian_policy.training.train import main


def test_resume_drops_a_torn_last_metrics_line(tmp_path: Path, capsys) -> None:
    common = [*TINY, "--steps=9", "--save_every=3", "--eval.every=0", "--eval.val_batches=1"]
    run = tmp_path / "run"
    kill_training_after(common, run, 3, tmp_path / "hf_cache")

    # the kill landed inside the write of the next line: its first half reached the file
    metrics = run / "metrics.jsonl"
    step = json.loads(metrics.read_text().splitlines()[-1])["step"]
    with metrics.open("a") as f:
        f.write(json.dumps({"step": step + 1, "kind": "train", "loss": 0.5})[:20])
    capsys.readouterr()
    assert main([*common, f"--output_dir={run}", "--resume"]) == 0
    assert f"warning: {metrics} line" in capsys.readouterr().err
    assert sorted(losses(run)) == list(range(1, 10))

    lines = metrics.read_text().splitlines()
    metrics.write_text("\n".join([lines[0], lines[1][:10], *lines[2:]]) + "\n")
    with pytest.raises(ValueError, match=rf"{metrics} line 2 must be a JSON object"):
        truncate_metrics(metrics, 9)
