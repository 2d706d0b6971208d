"""Pilots by name, as recipes and the command line name them: the one registry.

==============================  ===========================================================
name                            pilot
==============================  ===========================================================
``expert``                      the environment's privileged scripted expert
a profile of ``profiles.yaml``  :class:`SimulatedHumanPilot` around the env's
                                ``human_intent`` (:func:`make_intent`; else the expert)
``profile``                     the profile named by ``profile=`` (recording recipes'
                                ``pilot.profile``)
``noisy``                       :class:`NoisyPilot` around the expert (``eps=0.3``)
``laggy``                       :class:`LaggyPilot` around the expert (``p_repeat=0.8``)
``noop``                        :class:`NoopPilot`
``sensor_limited``              :class:`SensorLimitedPilot`: the expert blind to obstacles
``peer_noisy``, ``peer_laggy``  the shared-autonomy literature's pilots (:data:`PEER_PILOTS`):
                                ``noisy`` with ``eps=0.3``, ``laggy`` with ``p_repeat=0.85``
==============================  ===========================================================

:func:`register_pilot` adds a name: ``factory(env, **kwargs) -> pilot``; importing
:mod:`guardian_policy.recording` adds ``toy`` (the toy env's pilot) and ``replay`` (a
dataset's flights again). A pilot is a
:class:`~guardian_policy.pilots.base.Pilot` or anything with its methods (``reset(seed)``,
``act(observation, info)``, optionally ``gaze(t)``); :func:`make_pilot` refuses others.

Each environment names its expert in its :class:`~guardian_policy.envs.EnvSpec` and exposes its
control period ``dt`` (s) and the observation's ``fov_deg`` (horizontal, vertical) on its
unwrapped instance, which the simulated pilots need. An expert class with a
``for_env(env, **kwargs)`` constructor is built by it (ForestExpert reads the env's
action scaling); otherwise with ``rate_hz = 1 / dt`` where it takes one.

The human profiles (``profiles.yaml`` beside this module, installed with the package;
``profiles_file`` names a file of your own) describe the person, not the vehicle, and serve
every environment unchanged. What differs per vehicle comes from the environment:
the intention (the EnvSpec's ``human_intent``: on CanyonRun the expert's 2 stick axes
of the F-16; on ForestTarget a teleoperator's 4 commands vx, vy, vz, yaw rate, with a
person's speed choice, steering law and intermittent corrections; motor noise and gain
act on each), ``dt`` (the delay line), ``fov_deg`` (gaze noise in image units) and
``info["gaze_targets"]`` (what the eye fixates: for the drone the chair, the nearest tree
on the flight line, the path 2 s ahead).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

from guardian_policy.envs.spec import env_spec, made_env_id, resolve
from guardian_policy.pilots.base import Pilot
from guardian_policy.pilots.classic import LaggyPilot, NoisyPilot, NoopPilot, SensorLimitedPilot
from guardian_policy.pilots.simulated_human import SimulatedHumanPilot, load_profiles

OBSTACLE_KEYS = ("obstacle_kind", "obstacle_position", "obstacle_distance", "obstacle_boxes")


def env_timing(env: Any) -> tuple[float, tuple[float, float]]:
    """``(dt, fov_deg)`` of an environment (its unwrapped ``dt`` and ``fov_deg``)."""
    core = getattr(env, "unwrapped", env)
    dt = getattr(core, "dt", None)
    if dt is None:
        fps = getattr(core, "metadata", {}).get("render_fps")
        dt = 1.0 / fps if fps else 0.05
    return float(dt), tuple(getattr(core, "fov_deg", (120.0, 60.0)))


def _env_id(env: Any, what: str) -> str:
    env_id = made_env_id(env)
    if env_id is None:
        raise ValueError(f"env must be made by gymnasium.make (its spec names its id) to have {what}. "
                         f"Got {type(env).__name__} without an id.")
    return env_id


def _build(ref: Any, env: Any, kwargs: dict[str, Any]) -> Pilot:
    cls = resolve(ref)
    if hasattr(cls, "for_env"):  # controllers that read the env's action scaling
        return cls.for_env(env, **kwargs)
    # a controller that takes a control rate gets the env's; a constructor's own TypeError
    # (a bad keyword of the caller's) stays visible
    try:
        takes_rate = "rate_hz" in inspect.signature(cls).parameters
    except (TypeError, ValueError):  # builtins without a signature
        takes_rate = False
    if takes_rate and "rate_hz" not in kwargs:
        kwargs = {**kwargs, "rate_hz": 1.0 / env_timing(env)[0]}
    return cls(**kwargs)


def make_expert(env: Any, **kwargs: Any) -> Pilot:
    """The privileged expert of ``env``: its :class:`~guardian_policy.envs.EnvSpec`'s
    ``expert`` (looked up by the env's gymnasium id).

    Raises:
        ValueError: the env has no gymnasium id, no registered record, or its record names
            no expert.
    """
    spec = env_spec(_env_id(env, "an expert"))
    if spec.expert is None:
        raise ValueError(f"{spec.name} ({spec.env_id}) has no expert: its EnvSpec.expert is None.")
    return _build(spec.expert, env, kwargs)


def make_intent(env: Any, **kwargs: Any) -> Pilot:
    """What a simulated person intends to command on ``env``: its EnvSpec's ``human_intent``
    (ForestTarget: :class:`~guardian_policy.envs.forest.teleoperator.ForestTeleoperator`),
    or the expert where the record names none.

    Raises:
        ValueError: as :func:`make_expert`.
    """
    spec = env_spec(_env_id(env, "a simulated person"))
    if spec.human_intent is None:
        return make_expert(env, **kwargs)
    return _build(spec.human_intent, env, kwargs)


PilotFactory = Callable[..., Any]
"""``factory(env, **kwargs) -> pilot``."""
_FACTORIES: dict[str, PilotFactory] = {}


def register_pilot(name: str, factory: PilotFactory, *, overwrite: bool = False) -> None:
    """Make ``name`` a pilot of :func:`make_pilot` (and of recipes' ``pilot.name``).

    Raises:
        ValueError: an empty name, or one already registered without ``overwrite``.
        TypeError: ``factory`` is not callable.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string. Got {name!r}.")
    if not callable(factory):
        raise TypeError(f"factory must be callable. Got {type(factory).__name__}.")
    if name in _FACTORIES and not overwrite:
        raise ValueError(f"pilot {name!r} is already registered; pass overwrite=True to replace it.")
    _FACTORIES[name] = factory


def unregister_pilot(name: str) -> None:
    """Remove a name :func:`register_pilot` added (KeyError if none)."""
    del _FACTORIES[name]


def _profiles(profiles_file: str | Path | None = None) -> dict:
    profiles = load_profiles(profiles_file)
    clash = sorted(set(profiles) & set(_FACTORIES))
    if clash:
        raise ValueError(f"pilot profiles must not reuse the names of registered pilots {sorted(_FACTORIES)}. "
                         f"Got {clash}.")
    return profiles


def pilot_names(profiles_file: str | Path | None = None) -> list[str]:
    """Every name :func:`make_pilot` accepts (with the profiles of ``profiles_file``; None:
    the shipped ones)."""
    return [*_FACTORIES, *_profiles(profiles_file)]


def make_pilot(name: str, env: Any, *, profile: str | None = None, profiles_file: str | Path | None = None,
               **kwargs: Any) -> Pilot:
    """Build the pilot called ``name`` for ``env``; ``kwargs`` go to its factory (for
    ``expert`` to the expert itself, e.g. ``CanyonExpert(preferred_clearance=40.0)``).

    Args:
        name: a registered pilot (the module's table) or a profile name of ``profiles_file``.
        env: the environment flown (its expert, ``dt`` and ``fov_deg``).
        profile: for ``name="profile"``, the profile to build.
        profiles_file: a profiles file of your own
            (:func:`~guardian_policy.pilots.simulated_human.load_profiles`); None: the
            shipped profiles.

    Raises:
        ValueError: ``name`` is not a known pilot (the message lists them).
        FileNotFoundError: ``profiles_file`` does not exist.
        TypeError: the factory built something without ``reset`` and ``act``.
    """
    if name == "profile":
        if not profile:
            raise ValueError("pilot.profile must name a simulated pilot profile for pilot 'profile'. Got None.")
        name = profile
    profiles = _profiles(profiles_file)
    if name in _FACTORIES:
        pilot = _FACTORIES[name](env, **kwargs)
    elif name in profiles:
        dt, fov = env_timing(env)
        pilot = SimulatedHumanPilot(make_intent(env), profiles[name], dt=dt, fov_deg=fov)
    else:
        raise ValueError(f"pilot.name must be one of {[*_FACTORIES, 'profile', *profiles]}. Got {name!r}.")
    if not (callable(getattr(pilot, "act", None)) and callable(getattr(pilot, "reset", None))):
        raise TypeError(f"pilot {name!r} must have reset(seed) and act(observation, info). "
                        f"Got {type(pilot).__name__}.")
    return pilot


def reset_pilot(pilot: Any, seed: int | None) -> None:
    """``pilot.reset(seed)``, tolerating a pilot whose reset takes no seed."""
    try:
        takes_seed = len(inspect.signature(pilot.reset).parameters) > 0
    except (TypeError, ValueError):  # builtins without a signature
        takes_seed = True
    if takes_seed:
        pilot.reset(seed)
    else:
        pilot.reset()


#: The shared-autonomy literature's synthetic pilots (Reddy, Dragan & Levine 2018; Yoneda et
#: al. 2023, whose values these are): registered name -> (the package's pilot it is, its
#: keyword arguments). Noisy: a uniform random action with probability 0.3 each step;
#: laggy: the previous action again with probability 0.85 (the package's ``laggy`` default
#: is Reddy et al.'s 0.8).
PEER_PILOTS: dict[str, tuple[str, dict[str, float]]] = {
    "peer_noisy": ("noisy", {"eps": 0.3}),
    "peer_laggy": ("laggy", {"p_repeat": 0.85}),
}


def _variant(base: str, defaults: dict[str, Any]) -> PilotFactory:
    """A factory of the registered pilot ``base`` with keyword ``defaults`` (a caller's
    keyword arguments win)."""
    return lambda env, **kw: make_pilot(base, env, **{**defaults, **kw})


register_pilot("expert", make_expert)
register_pilot("noisy", lambda env, **kw: NoisyPilot(make_expert(env), **kw))
register_pilot("laggy", lambda env, **kw: LaggyPilot(make_expert(env), **kw))
register_pilot("noop", lambda env, **kw: NoopPilot(int(env.action_space.shape[0]), **kw))
register_pilot("sensor_limited", lambda env, hidden_keys=OBSTACLE_KEYS, **kw: SensorLimitedPilot(
    make_expert(env), hidden_keys, **kw))
for _name, (_base, _defaults) in PEER_PILOTS.items():
    register_pilot(_name, _variant(_base, _defaults))
