"""Test-wide settings: offline hubs, headless rendering, a small thread pool."""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

torch.set_num_threads(1)


import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _private_hf_cache(tmp_path_factory):
    # LeRobot loads parquet through datasets.Dataset.from_parquet, which copies every
    # dataset it opens into the HF cache; keep the tests' copies out of ~/.cache.
    import datasets.config

    old = datasets.config.HF_DATASETS_CACHE
    datasets.config.HF_DATASETS_CACHE = str(tmp_path_factory.mktemp("hf_cache"))
    yield
    datasets.config.HF_DATASETS_CACHE = old


@pytest.fixture
def nan_aware_check_env(monkeypatch):
    """gymnasium's ``check_env`` with NaN == NaN in its determinism comparison.

    The check compares step infos with ``np.allclose`` (NaN != NaN), and our envs' infos
    hold NaN on purpose (``gaze_targets`` out of view). Every check runs unchanged.
    """
    from gymnasium.utils import env_checker

    original = env_checker.data_equivalence

    def nan_aware(a, b, exact=False):
        if (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and a.dtype.kind == "f"):
            if exact:
                return bool(np.array_equal(a, b, equal_nan=True))
            return bool(np.allclose(a, b, rtol=1e-5, atol=1e-5, equal_nan=True))
        return original(a, b, exact)

    monkeypatch.setattr(env_checker, "data_equivalence", nan_aware)
    return env_checker.check_env
