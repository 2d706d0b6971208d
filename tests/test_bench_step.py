"""``guardian-policy bench step``: the whole control step is timed beside the forward pass
it contains (so it cannot be the cheaper of the two), for the shipped canyon guardian."""

from guardian_policy.bench.step import TARGETS_MS, main


def test_the_control_step_contains_the_forward_pass(capsys):
    out = main(["--presets", "canyon", "--repeats", "1"])
    canyon = out["canyon"]
    assert 0.0 < canyon["forward_ms"] < canyon["control_step_ms"]
    assert canyon["target_ms"] == TARGETS_MS["canyon"] == 2.0
    assert "control_step_ms" in capsys.readouterr().out
