"""The guardian as a LeRobot plugin: the policy adapter, its features and the env configs.

``lerobot-train --policy.type=guardian`` and ``lerobot-eval --env.type=canyon`` themselves
run, as the README writes them, in ``tests/test_readme.py``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from tensordict import TensorDict

from guardian_policy.lerobot import (
    CanyonEnv,
    ForestEnv,
    GuardianLeRobotConfig,
    GuardianLeRobotPolicy,
)
from guardian_policy.policies import GuardianPolicy

IMAGE = "observation.images.raycast"


def _features(state: bool = True) -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    inputs = {IMAGE: PolicyFeature(FeatureType.VISUAL, (3, 19, 33)),
              "observation.gaze": PolicyFeature(FeatureType.STATE, (3,))}
    if state:
        inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (9,))
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (2,))}


def _config(**kwargs) -> GuardianLeRobotConfig:
    inputs, outputs = _features()
    return GuardianLeRobotConfig(device="cpu", hidden_size=8, input_features=inputs,
                                 output_features=outputs, **kwargs)


@pytest.mark.parametrize("head", ["cfc", "lstm"])
def test_select_action_steps_the_package_policy(head: str) -> None:
    torch.manual_seed(0)
    adapter = GuardianLeRobotPolicy(_config(head=head, state_indices=[0, 2, 4]))
    by_hand = GuardianPolicy(adapter.config.guardian_config(), write_saliency=False)
    by_hand.load_state_dict(adapter.model.state_dict())
    b, steps = 3, 12
    images = torch.rand(steps, b, 3, 19, 33)
    states = torch.randn(steps, b, 9)

    adapter.reset()
    ours = torch.stack([adapter.select_action({IMAGE: images[t], "observation.state": states[t]})
                        for t in range(steps)])
    theirs, recurrent = [], by_hand.initial_state(b)
    for t in range(steps):
        td = by_hand(TensorDict({"observation": images[t], "state": states[t],
                                 "recurrent_state": recurrent}, [b]))
        theirs.append(td["action"])
        recurrent = td["next", "recurrent_state"]
    torch.testing.assert_close(ours, torch.stack(theirs), atol=1e-6, rtol=0)

    adapter.reset()  # a new episode starts from the zero state again
    again = adapter.select_action({IMAGE: images[0], "observation.state": states[0]})
    torch.testing.assert_close(again, ours[0], atol=1e-6, rtol=0)


def test_features_kept_and_refused() -> None:
    cfg = _config(state_indices=[1])
    GuardianLeRobotPolicy(cfg)
    assert sorted(cfg.input_features) == [IMAGE, "observation.state"]  # the gaze is dropped

    inputs, outputs = _features(state=False)
    with pytest.raises(ValueError, match="observation.state"):
        GuardianLeRobotPolicy(GuardianLeRobotConfig(device="cpu", state_indices=[1],
                                                    input_features=inputs, output_features=outputs))
    with pytest.raises(ValueError, match=r"observation\.raycast"):
        GuardianLeRobotPolicy(GuardianLeRobotConfig(
            device="cpu", output_features=outputs,
            input_features={"observation.raycast": PolicyFeature(FeatureType.STATE, (3, 19, 33))}))
    with pytest.raises(ValueError, match="image_key"):
        GuardianLeRobotPolicy(_config(image_key="observation.images.front"))
    with pytest.raises(ValueError, match="burn_in"):
        GuardianLeRobotConfig(device="cpu", seq_len=4, burn_in=4)


def test_forest_env_faces_lerobot() -> None:
    cfg = ForestEnv(rows=18, cols=32, max_time=0.2)
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    try:
        obs, info = env.reset(seed=0)
        assert obs["pixels"]["image"].shape == (18, 32, 3) and obs["pixels"]["image"].dtype == np.uint8
        assert obs["agent_pos"].shape == (11,) and info["is_success"] is False
        assert env.get_wrapper_attr("_max_episode_steps") == 2
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))
            done = terminated or truncated
        assert truncated and info["is_success"] is False
        assert env.render().dtype == np.uint8
    finally:
        env.close()
    assert cfg.features_map["pixels/image"] == "observation.images.image"
    assert CanyonEnv().features_map["pixels/raycast"] == IMAGE
