"""Pilots by name, as recipes and the command line name them.

==============================  ===========================================================
name                            pilot
==============================  ===========================================================
``expert``                      the environment's privileged scripted expert
a profile of ``profiles.yaml``  :class:`SimulatedHumanPilot` around the expert
``noisy``                       :class:`NoisyPilot` around the expert (``eps=0.3``)
``laggy``                       :class:`LaggyPilot` around the expert (``p_repeat=0.8``)
``noop``                        :class:`NoopPilot`
``sensor_limited``              :class:`SensorLimitedPilot`: the expert blind to obstacles
==============================  ===========================================================

Each environment names its expert in its :class:`~guardian_policy.envs.EnvSpec` and exposes its
control period ``dt`` (s) and the observation's ``fov_deg`` (horizontal, vertical) on its
unwrapped instance, which the simulated pilots need. An expert class with a
``for_env(env, **kwargs)`` constructor is built by it (ForestExpert reads the env's
action scaling); otherwise with ``rate_hz = 1 / dt`` where it takes one.

The human profiles (``profiles.yaml`` beside this module, installed with the package;
``profiles_file`` names a file of your own) describe the person, not the vehicle, and serve
every environment unchanged. What differs per vehicle comes from the environment: the
intention (its expert: 2 stick axes for CanyonRun's F-16, 4 commands vx, vy, vz, yaw rate
for ForestTarget's quadrotor, motor noise and gain acting on each), ``dt`` (the delay
line), ``fov_deg`` (gaze noise in image units) and ``info["gaze_targets"]`` (what the
eye fixates: for the drone the chair, the nearest tree on the flight line, the path 2 s
ahead). No further vehicle parameter was needed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from guardian_policy.envs.spec import env_spec, resolve
from guardian_policy.pilots.base import Pilot
from guardian_policy.pilots.classic import LaggyPilot, NoisyPilot, NoopPilot, SensorLimitedPilot
from guardian_policy.pilots.simulated_human import SimulatedHumanPilot, load_profiles

OBSTACLE_KEYS = ("obstacle_kind", "obstacle_position", "obstacle_distance", "obstacle_boxes")
CLASSIC = ("expert", "noisy", "laggy", "noop", "sensor_limited")


def env_timing(env: Any) -> tuple[float, tuple[float, float]]:
    """``(dt, fov_deg)`` of an environment (its unwrapped ``dt`` and ``fov_deg``)."""
    core = getattr(env, "unwrapped", env)
    dt = getattr(core, "dt", None)
    if dt is None:
        fps = getattr(core, "metadata", {}).get("render_fps")
        dt = 1.0 / fps if fps else 0.05
    return float(dt), tuple(getattr(core, "fov_deg", (120.0, 60.0)))


def make_expert(env: Any, **kwargs: Any) -> Pilot:
    """The privileged expert of ``env``: its :class:`~guardian_policy.envs.EnvSpec`'s
    ``expert`` (looked up by the env's gymnasium id).

    Raises:
        ValueError: the env has no gymnasium id, no registered record, or its record names
            no expert.
    """
    gym_spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", None), "spec", None)
    env_id = getattr(gym_spec, "id", None)
    if not isinstance(env_id, str):
        raise ValueError(f"env must be made by gymnasium.make (its spec names its id) to have an expert. "
                         f"Got {type(env).__name__} without an id.")
    spec = env_spec(env_id)
    if spec.expert is None:
        raise ValueError(f"{spec.name} ({env_id}) has no expert: its EnvSpec.expert is None.")
    expert_cls = resolve(spec.expert)
    if hasattr(expert_cls, "for_env"):  # experts that read the env's action scaling
        return expert_cls.for_env(env, **kwargs)
    dt, _ = env_timing(env)
    try:
        return expert_cls(rate_hz=1.0 / dt, **kwargs)
    except TypeError:
        return expert_cls(**kwargs)


def _profiles(profiles_file: str | Path | None = None) -> dict:
    profiles = load_profiles(profiles_file)
    clash = sorted(set(profiles) & set(CLASSIC))
    if clash:
        raise ValueError(f"pilot profiles must not reuse the names of scripted pilots {CLASSIC}. Got {clash}.")
    return profiles


def pilot_names(profiles_file: str | Path | None = None) -> list[str]:
    """Every name :func:`make_pilot` accepts (with the profiles of ``profiles_file``; None:
    the shipped ones)."""
    return [*CLASSIC, *_profiles(profiles_file)]


def make_pilot(name: str, env: Any, *, profiles_file: str | Path | None = None, **kwargs: Any) -> Pilot:
    """Build the pilot called ``name`` for ``env``; ``kwargs`` go to the wrapper, or for
    ``expert`` to the expert itself (e.g. ``CanyonExpert(preferred_clearance=40.0)``).

    Args:
        name: a scripted pilot of :data:`CLASSIC` or a profile name of ``profiles_file``.
        env: the environment flown (its expert, ``dt`` and ``fov_deg``).
        profiles_file: a profiles file of your own
            (:func:`~guardian_policy.pilots.simulated_human.load_profiles`); None: the
            shipped profiles.

    Raises:
        ValueError: ``name`` is not a known pilot (the message lists them).
        FileNotFoundError: ``profiles_file`` does not exist.
    """
    profiles = _profiles(profiles_file)
    if name not in CLASSIC and name not in profiles:
        raise ValueError(f"pilot must be one of {[*CLASSIC, *profiles]}. Got {name!r}.")
    if name == "noop":
        return NoopPilot(int(env.action_space.shape[0]))
    if name == "expert":
        return make_expert(env, **kwargs)
    expert = make_expert(env)
    if name == "noisy":
        return NoisyPilot(expert, **kwargs)
    if name == "laggy":
        return LaggyPilot(expert, **kwargs)
    if name == "sensor_limited":
        return SensorLimitedPilot(expert, kwargs.pop("hidden_keys", OBSTACLE_KEYS), **kwargs)
    dt, fov = env_timing(env)
    return SimulatedHumanPilot(expert, profiles[name], dt=dt, fov_deg=fov)
