"""CanyonRun-v0 inside gymnasium's AsyncVectorEnv and TorchRL's GymEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import guardian_policy.envs  # noqa: F401  (registers the ids)
from guardian_policy.envs import CANYON_RUN_ID


def _make():
    return gym.make(CANYON_RUN_ID, flight_distance=800.0)


def test_async_vector_env_two_envs():
    envs = gym.vector.AsyncVectorEnv([_make, _make])
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs["raycast"].shape == (2, 3, 19, 33)
        assert obs["state"].shape == (2, 9)
        assert info["position"].shape == (2, 3)
        for _ in range(5):
            obs, r, term, trunc, info = envs.step(np.zeros((2, 2), dtype=np.float32))
        assert r.shape == (2,) and not term.any()
        assert not np.array_equal(info["position"][0], info["position"][1])
    finally:
        envs.close()


def test_torchrl_gym_env_rollout():
    from torchrl.envs import GymEnv

    env = GymEnv(CANYON_RUN_ID, flight_distance=800.0)
    env.set_seed(0)
    td = env.rollout(4)
    assert td["raycast"].shape == (4, 3, 19, 33)
    # TorchRL's GymEnv renames an observation key "state" to "observation".
    assert td["observation"].shape == (4, 9)
    assert td["next", "reward"].shape == (4, 1)
    env.close()
