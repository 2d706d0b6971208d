"""One record per environment: what the package needs to know about an env beyond gymnasium.

A gymnasium id says how to make an env; an :class:`EnvSpec` says what the rest of the
package needs to fly, record and judge it: which observation entry the guardian sees, what
the action entries are called, who the privileged expert is, where a pilot looks, what the
episode record and the experiment report, which seeds are reserved, where a time to
collision comes from and which linear model a model-based QP uses. The package's own envs
register theirs the way a user's env does, from the env's own code, with no edit inside
the package::

    import gymnasium as gym
    from guardian_policy.envs import EnvSpec, register_env

    gym.register("my_lab/Hover-v0", entry_point="my_lab.hover:HoverEnv")
    register_env(EnvSpec(env_id="my_lab/Hover-v0", name="Hover", image_key="camera",
                         action_names=("thrust", "yaw"), expert="my_lab.hover:HoverExpert"))

A ``module:id`` gymnasium id (``"my_lab.hover:Hover-v0"``) imports its module first, as
``gym.make`` does, so a module that registers both its gymnasium id and its spec at import
is found by :func:`env_spec` from a recipe alone (the module must be trusted, see
:mod:`guardian_policy.utils.env_ids`).

Fields that name code (``expert``, ``human_intent``, ``record_fields``, ``reset_options``,
``qp_model``) take a callable or a ``"module:attr"`` string, resolved on use by
:func:`resolve`: the package's specs name their experts and models by string so that
describing an env imports none of its simulators.

This module imports nothing of the package but its argument checks.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from guardian_policy.utils.env_ids import check_env_id

CodeRef = str | Callable[..., Any]
"""A callable, or the ``"module:attr"`` path of one."""

TTC_SOURCES = (None, "raycast", "obstacles")


@dataclass(frozen=True)
class EnvSpec:
    """What the package knows about one gymnasium env (see the module docstring).

    ==========================  ====================================================
    field                       meaning
    ==========================  ====================================================
    ``env_id``                  the gymnasium id (without a ``module:`` prefix)
    ``name``                    short name for titles and errors (``"CanyonRun"``)
    ``image_key``               the Dict observation entry the guardian sees, (C, H, W)
    ``action_names``            one name per action entry (dataset ``names``, plots)
    ``expert``                  the privileged expert: a class or factory, built by
                                :func:`guardian_policy.pilots.make_expert`; None: none
    ``human_intent``            what a simulated person intends to command: a class or
                                factory like ``expert``, built by
                                :func:`guardian_policy.pilots.make_intent`; None: the
                                expert's command
    ``gaze_targets``            the names ``info["gaze_targets"]`` may hold
    ``default_control_rate``    control rate (Hz) when the env's kwargs set none
    ``record_fields``           last step's info -> the env's fields of an episode
                                record; None: the info fields the evaluators know
                                (:data:`guardian_policy.pilots.flight.INFO_FIELDS`)
    ``figures``                 per-condition figures the experiment summarizes
                                (names of ``guardian_policy.experiment.summary.FIELD_FIGURES``)
    ``paper``                   which of the paper's tables the experiment shows
                                beside its results (``"simulation"``, ``"field"``,
                                None: none)
    ``reset_options``           seed -> ``env.reset`` options; None: the seed decides
    ``ttc``                     the time-to-collision source of the risk filter:
                                ``"raycast"`` (a depth channel), ``"obstacles"`` (the
                                info's nearest obstacles) or None (no risk filter)
    ``qp_model``                ``dt -> LinearModel`` of a model-based cooperative QP;
                                None: model-free only
    ``task``                    the task text of recorded datasets
    ``attention_analysis``      whether the CfC-vs-LSTM saliency analysis applies
                                (ray images with a waypoint channel)
    ``video_image``, ``video_scale``  how a flight video draws the observation
                                (``"raycast"`` or ``"rgb"``; display pixels per pixel)
    ``privileged_state``        ``info -> float32 (P,)``: what an asymmetric critic may
                                read that the guardian does not see (the fine-tuner's
                                value network); None: the critic reads ``"state"``
    ``reserved_seeds``          ``(first, last, use)`` seed ranges of recordings,
                                validation, tuning and identification: no evaluation
                                or experiment flight may use them
    ==========================  ====================================================

    Raises:
        ValueError: a field of the wrong kind; the message names the field and the value.
    """

    env_id: str
    name: str
    image_key: str
    action_names: tuple[str, ...]
    expert: CodeRef | None = None
    human_intent: CodeRef | None = None
    gaze_targets: tuple[str, ...] = ()
    default_control_rate: float = 20.0
    record_fields: CodeRef | None = None
    figures: tuple[str, ...] = ()
    paper: str | None = None
    reset_options: CodeRef | None = None
    ttc: str | None = None
    qp_model: CodeRef | None = None
    task: str = ""
    attention_analysis: bool = False
    video_image: str = "rgb"
    video_scale: int = 1
    privileged_state: CodeRef | None = None
    reserved_seeds: tuple[tuple[int, int, str], ...] = ()

    def __post_init__(self) -> None:
        for name in ("env_id", "name", "image_key"):
            value = getattr(self, name)
            if not (isinstance(value, str) and value):
                raise ValueError(f"EnvSpec.{name} must be a non-empty string. Got {value!r}.")
        if ":" in self.env_id:
            raise ValueError(f"EnvSpec.env_id must be the registered id, without a module prefix. "
                             f"Got {self.env_id!r}.")
        for name in ("action_names", "gaze_targets", "figures"):
            value = getattr(self, name)
            if not (isinstance(value, tuple) and all(isinstance(v, str) and v for v in value)):
                raise ValueError(f"EnvSpec.{name} must be a tuple of non-empty strings. Got {value!r}.")
        if not self.action_names:
            raise ValueError("EnvSpec.action_names must name at least one action entry. Got ().")
        for name in ("expert", "human_intent", "record_fields", "reset_options", "qp_model", "privileged_state"):
            value = getattr(self, name)
            if value is not None and not callable(value) and not _is_ref(value):
                raise ValueError(f"EnvSpec.{name} must be a callable, a 'module:attr' string or None. "
                                 f"Got {value!r}.")
        rate = self.default_control_rate
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0:
            raise ValueError(f"EnvSpec.default_control_rate must be a positive number of Hz. Got {rate!r}.")
        if self.ttc not in TTC_SOURCES:
            raise ValueError(f"EnvSpec.ttc must be one of {TTC_SOURCES}. Got {self.ttc!r}.")
        if self.video_image not in ("raycast", "rgb"):
            raise ValueError(f"EnvSpec.video_image must be 'raycast' or 'rgb'. Got {self.video_image!r}.")
        if isinstance(self.video_scale, bool) or not isinstance(self.video_scale, int) or self.video_scale < 1:
            raise ValueError(f"EnvSpec.video_scale must be a positive integer. Got {self.video_scale!r}.")
        for row in self.reserved_seeds:
            ok = (isinstance(row, tuple) and len(row) == 3 and all(isinstance(v, int) for v in row[:2])
                  and 0 <= row[0] <= row[1] and isinstance(row[2], str) and row[2])
            if not ok:
                raise ValueError(f"EnvSpec.reserved_seeds must hold (first, last, use) rows with "
                                 f"0 <= first <= last. Got {row!r}.")

    def check_seeds(self, seeds: range, what: str) -> None:
        """Raise ValueError when ``seeds`` meet a reserved range (the message names both)."""
        for first, last, use in self.reserved_seeds:
            if seeds.start <= last and first < seeds.stop:
                raise ValueError(f"{what} seeds {seeds.start}..{seeds.stop - 1} overlap {self.name}'s "
                                 f"{use} seeds {first}..{last}; see the seeds table of "
                                 "guardian_policy.training.config.")

    def options_for(self, seed: int) -> dict[str, Any] | None:
        """``env.reset`` options of ``seed`` (None where the spec has no ``reset_options``)."""
        return None if self.reset_options is None else resolve(self.reset_options)(int(seed))


_SPECS: dict[str, EnvSpec] = {}


def _is_ref(value: object) -> bool:
    return isinstance(value, str) and value.count(":") == 1 and all(value.split(":"))


def resolve(ref: CodeRef) -> Callable[..., Any]:
    """The callable ``ref`` names: itself, or ``attr`` of module ``module`` for
    ``"module:attr"`` (imported on first use)."""
    if callable(ref):
        return ref
    if not _is_ref(ref):
        raise ValueError(f"ref must be a callable or a 'module:attr' string. Got {ref!r}.")
    module, attr = ref.split(":")
    target = importlib.import_module(module)
    try:
        return getattr(target, attr)
    except AttributeError:
        raise ValueError(f"{ref!r}: module {module!r} has no attribute {attr!r}.") from None


def register_env(spec: EnvSpec, *, replace: bool = False) -> EnvSpec:
    """Make ``spec`` the record of ``spec.env_id``; returns it.

    Registering the same record again is a no-op (a module imported twice); a different
    record under a registered id needs ``replace=True``.

    Raises:
        TypeError: ``spec`` is not an :class:`EnvSpec`.
        ValueError: another record is registered under the id and ``replace`` is False.
    """
    if not isinstance(spec, EnvSpec):
        raise TypeError(f"spec must be an EnvSpec. Got {type(spec).__name__}.")
    known = _SPECS.get(spec.env_id)
    if known is not None and known != spec and not replace:
        raise ValueError(f"env_id {spec.env_id!r} already has an EnvSpec ({known.name}); pass "
                         f"replace=True to replace it.")
    _SPECS[spec.env_id] = spec
    return spec


def registered_envs() -> Mapping[str, EnvSpec]:
    """Every registered record, by gymnasium id (a read-only view)."""
    return MappingProxyType(_SPECS)


def made_env_id(env: Any) -> str | None:
    """The gymnasium id ``env`` was made under (None: not made by ``gym.make``)."""
    gym_spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", None), "spec", None)
    env_id = getattr(gym_spec, "id", None)
    return env_id if isinstance(env_id, str) else None


def find_env_spec(env_id: str | None) -> EnvSpec | None:
    """The registered record of ``env_id`` (a ``module:`` prefix ignored), or None; imports
    nothing."""
    if not isinstance(env_id, str):
        return None
    return _SPECS.get(env_id.split(":", 1)[-1])


def env_spec(env_id: str, *, allow_modules: tuple[str, ...] = ()) -> EnvSpec:
    """The record of ``env_id``.

    A ``module:id`` id first imports its module (a trusted one only, as ``gym.make`` would
    import it: :func:`~guardian_policy.utils.env_ids.check_env_id`), whose import may register
    the record; the record is then looked up under ``id``.

    Raises:
        ValueError: no record for the id (the message lists the registered ones and how to
            register one), or an untrusted module.
    """
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env_id must be a non-empty gymnasium id. Got {env_id!r}.")
    bare = env_id
    if ":" in env_id:
        module, bare = env_id.split(":", 1)
        if bare not in _SPECS:
            check_env_id(env_id, allow_modules=allow_modules)
            importlib.import_module(module)
    if bare not in _SPECS:
        raise ValueError(f"env_id {env_id!r} has no EnvSpec: registered are {sorted(_SPECS)}. Register "
                         f"one with guardian_policy.envs.register_env(EnvSpec(...)) in the module that "
                         f"registers the gymnasium id.")
    return _SPECS[bare]


def image_entry(space: Any, image_key: str | None = None, env_id: str | None = None) -> str:
    """The entry of a Dict observation ``space`` that holds the guardian's image.

    ``image_key`` where given (it must be an entry); else the ``image_key`` of ``env_id``'s
    registered :class:`EnvSpec`; else the one ``(C, H, W)`` Box of the Dict.

    Raises:
        ValueError: ``space`` is not a Dict, ``image_key`` is not one of its entries, or no
            record names the image and the Dict holds no single ``(C, H, W)`` entry.
    """
    spaces = getattr(space, "spaces", None)
    if not isinstance(spaces, Mapping):
        raise ValueError(f"the observation space must be a Dict holding an image. Got {space}.")
    if image_key is None:
        spec = find_env_spec(env_id)
        if spec is not None and spec.image_key in spaces:
            return spec.image_key
        images = [k for k, s in spaces.items() if len(getattr(s, "shape", None) or ()) == 3]
        if len(images) != 1:
            raise ValueError(f"image_key must be given: the observation entries "
                             f"{ {k: getattr(s, 'shape', None) for k, s in spaces.items()} } hold "
                             f"{len(images)} images (C, H, W) and no EnvSpec names one.")
        return images[0]
    if image_key not in spaces:
        raise ValueError(f"image_key must be an entry of the env's observation {sorted(spaces)}. Got {image_key!r}.")
    return image_key
