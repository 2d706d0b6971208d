"""Environments: CanyonRun (JSBSim fixed-wing canyon flight), ForestTarget (RotorPy quadrotor).

Importing this package registers the gymnasium ids below; nothing heavy (JSBSim, RotorPy,
trimesh, Embree) is imported until an env is made.

| id | class |
|---|---|
| ``guardian_policy/CanyonRun-v0`` | :class:`guardian_policy.envs.canyon.canyon_run.CanyonRunEnv` |
| ``guardian_policy/ForestTarget-v0`` | :class:`guardian_policy.envs.forest.forest_target.ForestTargetEnv` |

Each env also registers an :class:`EnvSpec` (:mod:`guardian_policy.envs.spec`): what the
package needs to know about it (image key, action names, expert, gaze targets, record
fields, reserved seeds, time-to-collision source, QP model). A user's env registers its
own the same way, with :func:`register_env`, and :func:`env_spec` looks any of them up.

In TorchRL, :func:`torchrl_env` (:mod:`guardian_policy.envs.torchrl_adapter`, imported on
first use) gives either env the keys a guardian reads, ``InitTracker`` and a policy's primer.
:func:`canyon_vector_env` (or ``gymnasium.make_vec(CANYON_RUN_ID, n,
vectorization_mode="vector_entry_point")``) steps ``n`` CanyonRun flights in one process,
bit-identical to ``n`` single envs (:mod:`guardian_policy.envs.canyon.vector`); with
``autoreset_mode="disabled"`` :func:`torchrl_env` takes it as one TorchRL env of batch size
``(n,)``.
"""

from __future__ import annotations

import gymnasium as gym

from guardian_policy.envs.canyon.spec import CANYON_RUN_ID, CANYON_SPEC
from guardian_policy.envs.forest.spec import FOREST_SPEC, FOREST_TARGET_ID
from guardian_policy.envs.spec import EnvSpec, env_spec, register_env, registered_envs, resolve


def register_envs() -> None:
    """Register the package's envs with gymnasium and their :class:`EnvSpec` records (safe to
    call more than once)."""
    register_env(CANYON_SPEC)
    register_env(FOREST_SPEC)
    if CANYON_RUN_ID not in gym.registry:
        gym.register(
            id=CANYON_RUN_ID,
            entry_point="guardian_policy.envs.canyon.canyon_run:CanyonRunEnv",
            vector_entry_point="guardian_policy.envs.canyon.vector:CanyonVectorEnv",
            disable_env_checker=False,
        )
    if FOREST_TARGET_ID not in gym.registry:
        gym.register(
            id=FOREST_TARGET_ID,
            entry_point="guardian_policy.envs.forest.forest_target:ForestTargetEnv",
            disable_env_checker=False,
        )


register_envs()


def __getattr__(name: str):
    # importing the package registers the envs and loads nothing heavy: torchrl and the
    # canyon's simulator load when their functions are asked for
    if name == "torchrl_env":
        from guardian_policy.envs.torchrl_adapter import torchrl_env

        return torchrl_env
    if name == "canyon_vector_env":
        from guardian_policy.envs.canyon.vector import canyon_vector_env

        return canyon_vector_env
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["CANYON_RUN_ID", "FOREST_TARGET_ID", "EnvSpec", "canyon_vector_env", "env_spec", "register_env",
           "register_envs", "registered_envs", "resolve", "torchrl_env"]
