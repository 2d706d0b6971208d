"""``guardian-policy bench collect`` and ``bench finetune --collectors``: every collector asked
for is timed in the same run and reported beside the others."""

import pytest

from guardian_policy.bench import collect, finetune


def test_collect_times_the_single_env_and_each_batch_side_by_side(capsys):
    out = collect.main(["--batch", "2", "3", "--frames", "60", "--rounds", "2"])
    assert len(out["single"]) == 2 and sorted(out["batches"]) == [2, 3]
    for v in out["batches"].values():
        assert len(v["frames_per_cpu_s"]) == len(v["ratio"]) == 2
        for rate, ratio, single in zip(v["frames_per_cpu_s"], v["ratio"], out["single"], strict=True):
            assert rate > 0 and ratio == pytest.approx(rate / single)
    printed = capsys.readouterr().out
    assert "single (GymEnv, batch 1)" in printed and "batched N=3" in printed


def test_finetune_times_each_collector_kind_on_the_same_slots(capsys):
    out = finetune.main(["--num-envs", "2", "--frames", "64", "--batches", "1",
                         "--collectors", "serial", "vectorized"])
    assert out["collectors"] == ["serial", "vectorized"] and out["num_envs"] == 2
    for kind in ("serial", "vectorized"):
        assert out["collected"][kind]["frames_per_s"] > 0 and out["collected"][kind]["frames_per_cpu_s"] > 0
    assert out["collected_frames_per_s"] == out["collected"]["serial"]["frames_per_s"]
    printed = capsys.readouterr().out
    assert "collected, serial" in printed and "collected, vectorized" in printed


@pytest.mark.parametrize("module, argv, message", [
    (collect, ["--batch", "0"], "--batch must be >= 1"),
    (collect, ["--frames", "0"], "--frames must be >= 1"),
    (finetune, ["--serial", "--collectors", "vectorized"], "give --serial or --collectors"),
    (finetune, ["--collectors", "threads"], "invalid choice: 'threads'"),
])
def test_bad_arguments_are_refused_by_name(module, argv, message, capsys):
    with pytest.raises(SystemExit):
        module.main(argv)
    assert message in capsys.readouterr().err
