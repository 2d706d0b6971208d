"""The recording config: a draccus dataclass that YAML recipes and ``--a.b=value`` fill."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from guardian_policy.data.video import DEFAULT_VCODEC
from guardian_policy.envs.canyon.spec import CANYON_RUN_ID
from guardian_policy.envs.spec import find_env_spec
from guardian_policy.recording.augment import AugmentConfig


@dataclass
class EnvConfig:
    """Which env is flown."""

    id: str = CANYON_RUN_ID
    """Registered gymnasium id; a ``module:id`` imports ``module`` first, so only trusted modules
    are accepted (:mod:`guardian_policy.utils.env_ids`)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``gymnasium.make``."""
    image_key: str | None = None
    """The image entry of the Dict observation; null: the one the env's ``EnvSpec`` names,
    else the Dict's one ``(C, H, W)`` entry."""
    state_key: str | None = "state"
    """The state vector entry, or null for none."""
    state_names: list[str] | None = None
    """Names of the state entries (stored as LeRobot ``names``)."""
    action_names: list[str] | None = None
    """Names of the action entries (LeRobot ``names``); null: the env's
    ``EnvSpec.action_names`` (:mod:`guardian_policy.envs.spec`), else none."""
    reset_options: list[dict[str, Any]] | None = None
    """``options`` of ``env.reset``: the episode of seed ``s`` gets entry
    ``(s - seed) % len`` (a schedule, e.g. ForestTarget's start points and seasons); null:
    none. Stored per episode in ``meta/guardian_episodes.jsonl``."""
    fps: int | None = None
    """Control rate (Hz) written as the dataset's fps; null reads ``env.metadata["render_fps"]``."""


@dataclass
class PilotConfig:
    """Who flies (see :mod:`guardian_policy.pilots.registry`)."""

    name: str = "expert"
    """A pilot name of ``guardian_policy.pilots.pilot_names()`` (``profile``: the one
    named by ``profile``)."""
    profile: str | None = None
    """Simulated pilot profile (pilot ``profile``)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the pilot's factory."""


@dataclass
class DatasetConfig:
    """Where and how the LeRobot dataset is written."""

    root: str = "data_local/canyon_expert"
    """Local folder of the dataset; must not exist (unless ``overwrite``)."""
    repo_id: str = "local/canyon_expert"
    """LeRobot repo id (a name only: nothing is pushed)."""
    task: str | None = None
    """LeRobot task string of every frame; null: the env's ``EnvSpec.task``, else the env id."""
    robot_type: str | None = None
    """LeRobot robot_type (e.g. the aircraft model)."""
    float_copy: bool = True
    """Also store the image as lossless float32 (8-bit images resolve 1/255)."""
    video: bool = False
    """Store the image feature as video (LeRobot ``"video"`` dtype, one MP4 stream) instead
    of 8-bit PNGs; see :mod:`guardian_policy.data.video`."""
    vcodec: str = DEFAULT_VCODEC
    """Video encoder (LeRobot ``vcodec``) when ``video``."""
    overwrite: bool = False
    """Delete an existing ``root`` first."""


@dataclass
class RecordConfig:
    """``guardian-policy record RECIPE [--a.b=value ...]``: record N episodes into a dataset."""

    env: EnvConfig = field(default_factory=EnvConfig)
    pilot: PilotConfig = field(default_factory=PilotConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    episodes: int = 10
    """Episodes to record."""
    seed: int = 0
    """Episode ``i`` is reset with seed ``seed + i`` (env, pilot and perturbations)."""
    max_steps: int | None = None
    """Cut episodes after this many steps (null: the env's own limit)."""
    workers: int = 1
    """Worker processes; each records a block of seeds into its own dataset, then they are
    merged with LeRobot's ``aggregate_datasets``."""
    progress: bool = True
    """Show a progress bar (episodes, frames, crashes)."""

    def fill_from_env_spec(self) -> None:
        """Fill ``env.image_key``, ``env.action_names`` and ``dataset.task`` left null from the env's registered
        :class:`~guardian_policy.envs.EnvSpec` (a user's env registers its record when its
        module is imported, so this runs again once the env is made)."""
        spec = find_env_spec(self.env.id)
        if spec is None:
            return
        if self.env.image_key is None:
            self.env.image_key = spec.image_key
        if self.env.action_names is None:
            self.env.action_names = list(spec.action_names)
        if self.dataset.task is None and spec.task:
            self.dataset.task = spec.task

    def __post_init__(self) -> None:
        self.fill_from_env_spec()
        if self.episodes < 1:
            raise ValueError(f"episodes must be a positive integer. Got {self.episodes}.")
        if self.workers < 1:
            raise ValueError(f"workers must be a positive integer. Got {self.workers}.")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer or null. Got {self.max_steps}.")
        if self.env.reset_options is not None and (
            not self.env.reset_options or not all(isinstance(o, dict) for o in self.env.reset_options)
        ):
            raise ValueError(
                "env.reset_options must be null or a non-empty list of dicts (reset options). "
                f"Got {self.env.reset_options!r}."
            )
        if self.env.fps is not None and self.env.fps < 1:
            raise ValueError(f"env.fps must be a positive integer or null. Got {self.env.fps}.")
