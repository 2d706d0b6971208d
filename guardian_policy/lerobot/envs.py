"""CanyonRun and ForestTarget as LeRobot env types: ``lerobot-eval --env.type=canyon|forest``.

LeRobot's rollout reads observations as ``{"pixels": {name: uint8 (H, W, C)}, "agent_pos":
float (S,)}`` (it turns them into ``observation.images.<name>`` and ``observation.state``,
the keys of the package's datasets), success as ``info["is_success"]`` at the episode's
end, the step limit as the env's ``_max_episode_steps`` and video frames from
``render()`` in ``rgb_array`` mode. :class:`LeRobotObservations` gives the package's envs
that face; importing this module registers them with gymnasium under
``guardian_policy_lerobot/<name>`` and the configs with LeRobot.

====================  ================================  =====================================
env type              gymnasium id (wrapped)            success
====================  ================================  =====================================
``canyon``            ``guardian_policy/CanyonRun-v0``    flew ``flight_distance`` without a crash
``forest``            ``guardian_policy/ForestTarget-v0`` reached the chair (``info["success"]``)
====================  ================================  =====================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from guardian_policy.data.features import quantize_image
from guardian_policy.envs import CANYON_RUN_ID, FOREST_TARGET_ID
from guardian_policy.envs.canyon.spec import IMAGE_KEY as CANYON_IMAGE_KEY

NAMESPACE = "guardian_policy_lerobot"
CANYON_ID = f"{NAMESPACE}/CanyonRun-v0"
FOREST_ID = f"{NAMESPACE}/ForestTarget-v0"
CANYON_STATE_SIZE = 9
FOREST_STATE_SIZE = 11


class LeRobotObservations(gym.Wrapper):
    """A package env with the observations and info LeRobot's rollout reads.

    ================  =============================  =========================================
    key               shape                          from
    ================  =============================  =========================================
    ``pixels/<key>``  (H, W, C) uint8                the env's ``<key>`` image (C, H, W) in
                                                     [0, 1], rounded to 8 bits as the
                                                     datasets' PNG images are
    ``agent_pos``     (S,) float32                   the env's ``"state"``
    ================  =============================  =========================================

    ``info["is_success"]`` is added to every ``reset`` and ``step`` (False until the episode
    ends in success).

    Args:
        env: the package env (observation dict with ``image_key`` and ``"state"``).
        image_key: its image observation.
        success: ``(env, info, terminated, truncated) -> bool``.
    """

    def __init__(self, env: gym.Env, image_key: str,
                 success: Callable[[gym.Env, dict[str, Any], bool, bool], bool]) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or image_key not in space.spaces or "state" not in space.spaces:
            raise ValueError(f"env must observe a dict with {image_key!r} and 'state'. Got {space}.")
        c, h, w = space[image_key].shape
        self.image_key, self._success = image_key, success
        self.observation_space = spaces.Dict({
            "pixels": spaces.Dict({image_key: spaces.Box(0, 255, (h, w, c), np.uint8)}),
            "agent_pos": space["state"],
        })
        # what LeRobot's rollout reads as its step limit (the env truncates there itself)
        self._max_episode_steps = int(env.unwrapped.max_steps)

    def _observation(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        image = quantize_image(obs[self.image_key]).transpose(1, 2, 0)  # (H, W, C)
        return {"pixels": {self.image_key: np.ascontiguousarray(image)},
                "agent_pos": np.asarray(obs["state"], dtype=np.float32)}

    def reset(self, **kwargs: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return self._observation(obs), {**info, "is_success": False}

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = {**info, "is_success": bool(self._success(self.env, info, terminated, truncated))}
        return self._observation(obs), reward, terminated, truncated, info


def _canyon_success(env: gym.Env, info: dict[str, Any], terminated: bool, truncated: bool) -> bool:
    # the env truncates at flight_distance or at max_steps: only the first is a success
    return truncated and not info["crash"] and info["distance"] >= env.unwrapped.flight_distance


def _forest_success(env: gym.Env, info: dict[str, Any], terminated: bool, truncated: bool) -> bool:
    return bool(info["success"])


def make_canyon(**kwargs: Any) -> LeRobotObservations:
    """``guardian_policy/CanyonRun-v0`` (its keyword arguments) facing LeRobot."""
    return LeRobotObservations(gym.make(CANYON_RUN_ID, disable_env_checker=True, **kwargs).unwrapped,
                               CANYON_IMAGE_KEY, _canyon_success)


def make_forest(**kwargs: Any) -> LeRobotObservations:
    """``guardian_policy/ForestTarget-v0`` (its keyword arguments) facing LeRobot."""
    return LeRobotObservations(gym.make(FOREST_TARGET_ID, disable_env_checker=True, **kwargs).unwrapped,
                               "image", _forest_success)


def register_envs() -> None:
    """Register the LeRobot-facing gymnasium ids (safe to call more than once)."""
    for env_id, entry in ((CANYON_ID, make_canyon), (FOREST_ID, make_forest)):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"{__name__}:{entry.__name__}", disable_env_checker=True)


def _features(image_name: str, image_shape: tuple[int, int, int], state_size: int,
              action_size: int) -> tuple[dict[str, PolicyFeature], dict[str, str]]:
    """LeRobot's ``features`` (env keys, images (H, W, C)) and ``features_map`` (to the
    datasets' keys) for one image and the state vector."""
    pixels = f"pixels/{image_name}"
    features = {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_size,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(state_size,)),
        pixels: PolicyFeature(type=FeatureType.VISUAL, shape=image_shape),
    }
    features_map = {ACTION: ACTION, "agent_pos": OBS_STATE, pixels: f"{OBS_IMAGES}.{image_name}"}
    return features, features_map


@dataclass
class _GuardianEnvConfig(EnvConfig):
    """What the two env configs share: the gymnasium id under ``guardian_policy_lerobot/``
    and the module that registers it."""

    render_mode: str = "rgb_array"
    """``"rgb_array"``: lerobot-eval writes videos of the first episodes from it."""

    @property
    def package_name(self) -> str:
        return __name__

    @property
    def gym_id(self) -> str:
        return f"{NAMESPACE}/{self.task}"


@EnvConfig.register_subclass("canyon")
@dataclass
class CanyonEnv(_GuardianEnvConfig):
    """CanyonRun (JSBSim fixed-wing canyon flight), ray-cast image ``observation.images.raycast``."""

    task: str | None = "CanyonRun-v0"
    fps: int = 20
    mode: str = "regular"
    """``"regular"``, ``"narrow"`` or ``"gaps"``."""
    aircraft: str = "f16"
    flight_distance: float | None = None
    """Along-track length of an episode (m); None: the env's default (9,000 m for the F-16)."""
    episode_length: int | None = None
    """Step limit; None: the env's default (twice a cruise-speed flight)."""
    obstacles: bool = True
    rows: int = 19
    cols: int = 33

    def __post_init__(self) -> None:
        self.features, self.features_map = _features(
            CANYON_IMAGE_KEY, (self.rows, self.cols, 3), CANYON_STATE_SIZE, 2)

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return {"mode": self.mode, "aircraft": self.aircraft, "control_rate": float(self.fps),
                "flight_distance": self.flight_distance, "max_steps": self.episode_length,
                "obstacles": self.obstacles, "rows": self.rows, "cols": self.cols,
                "render_mode": self.render_mode}


@EnvConfig.register_subclass("forest")
@dataclass
class ForestEnv(_GuardianEnvConfig):
    """ForestTarget (RotorPy quadrotor to a red chair), RGB image ``observation.images.image``."""

    task: str | None = "ForestTarget-v0"
    fps: int = 10
    max_time: float = 60.0
    """Seconds of flight before truncation (``fps * max_time`` steps)."""
    season: str | None = None
    """``"spring"``, ``"autumn"``, ``"winter"`` or None (drawn per seed)."""
    rows: int = 72
    cols: int = 128
    """The image's size (the env's default, what the shipped forest policies read)."""

    def __post_init__(self) -> None:
        self.features, self.features_map = _features(
            "image", (self.rows, self.cols, 3), FOREST_STATE_SIZE, 4)

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return {"resolution": (self.rows, self.cols), "control_rate": float(self.fps),
                "max_time": self.max_time, "season": self.season, "render_mode": self.render_mode}


register_envs()
