"""``guardian-policy bench env canyon``: each ray grid asked for is timed on its own env, and
the FDM and ray casting, timed inside the step, fit in it."""

import pytest

from guardian_policy.bench.env import main


def test_each_ray_grid_is_timed_on_its_own_env(capsys):
    out = main(["canyon", "--steps", "30", "--resets", "1", "--ray-foveation", "0", "0.6"])
    assert [g["ray_foveation"] for g in out["grids"]] == [0.0, 0.6]
    for g in out["grids"]:
        assert g["steps"] == 30 and g["rays"] == 19 * 33
        assert g["fdm_us"] > 0 and g["raycast_us"] > 0
        assert g["fdm_us"] + g["raycast_us"] < g["step_us"]  # the rest (world, reward, info) costs too
    printed = capsys.readouterr().out
    assert "even ray grid" in printed and "ray_foveation=0.6" in printed


@pytest.mark.parametrize("argv, message", [
    (["canyon", "--ray-foveation", "1.0"], "--ray-foveation must be in [0, 1). Got 1."),
    (["canyon", "--ray-foveation", "0", "0.6", "--batch", "8"], "--batch times one ray grid"),
    (["guardian_policy/ForestTarget-v0", "--ray-foveation", "0.6"],
     "--ray-foveation is CanyonRun's (env canyon). Got env 'guardian_policy/ForestTarget-v0'."),
])
def test_a_bad_ray_grid_is_refused_by_name(argv, message, capsys):
    with pytest.raises(SystemExit):
        main(argv)
    assert message in capsys.readouterr().err
