"""The environment is the one pyproject.toml pins, and the parts later layers need work here."""

import importlib.metadata as md
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
PINS = [Requirement(r) for r in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]]


@pytest.mark.parametrize("req", PINS, ids=[r.name for r in PINS])
def test_installed_version_satisfies_pin(req):
    version = md.version(req.name)
    assert req.specifier.contains(version, prereleases=True), f"{req.name} {version} not {req.specifier}"


def test_torch_is_admitted_by_lerobot():
    lerobot = [Requirement(r) for r in md.requires("lerobot") if "extra" not in r]
    torch_req = next(r for r in lerobot if r.name == "torch")
    assert torch_req.specifier.contains(md.version("torch").split("+")[0])


def test_embree_ray_casting_backend_is_used():
    import numpy as np
    import trimesh

    mesh = trimesh.creation.box(extents=(2, 2, 2))
    assert type(mesh.ray).__module__ == "trimesh.ray.ray_pyembree"
    locs, _, _ = mesh.ray.intersects_location(np.array([[-5.0, 0, 0]]), np.array([[1.0, 0, 0]]))
    assert np.allclose(sorted(locs[:, 0])[0], -1.0)


def test_mujoco_offscreen_rendering_with_osmesa():
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("PointMaze_UMaze-v3", render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
    finally:
        env.close()
    assert frame.shape == (480, 480, 3) and frame.std() > 1.0


def test_lerobot_dataset_imports_offline():
    import os

    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: F401

    assert os.environ.get("HF_HUB_OFFLINE") == "1"
