"""The package's envs (or any gymnasium env with an image and a ``"state"`` vector) as TorchRL
envs, with the keys a guardian reads.

TorchRL's ``GymEnv`` renames a Dict observation's ``"state"`` entry to ``"observation"``
(its name for a lone state vector), which is where a guardian reads its *image*: the two
entries must be renamed in turn (state vector back to ``"state"`` first, then the image to
``"observation"``), ``"is_init"`` marked by an ``InitTracker``, and a recurrent policy's
state carried from step to step by its ``TensorDictPrimer``; :func:`torchrl_env` does all
three. Without the primer TorchRL drops the policy's ``("next", "recurrent_state")`` between
steps and the policy restarts from a zero state every step; the
:class:`CarriedStateCheck` that :func:`torchrl_env` appends makes that an error.

The envs layer knows nothing of policies: a policy is duck-typed here (its
``make_tensordict_primer()`` and ``in_keys``), as :class:`~guardian_policy.pilots.NetworkPilot`
does.

====================  ==================  =========================================
key                   shape               what
====================  ==================  =========================================
``"observation"``     (C, H, W) float32   the image (``"raycast"`` / ``"image"``)
``"state"``           (S,) float32        the env's state vector
``"is_init"``         (1,) bool           True on the first step of an episode
``"recurrent_state"`` the policy's        zeros at reset (only with ``policy=``)
====================  ==================  =========================================
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch
from tensordict.utils import unravel_key
from torchrl.envs import Compose, EnvBase, InitTracker, RenameTransform, Transform, TransformedEnv
from torchrl.envs.libs.gym import GymEnv, GymWrapper

from guardian_policy.envs.spec import image_entry
from guardian_policy.keys import ENV_STATE_KEY, OBSERVATION_KEY

_GYM_STATE = ENV_STATE_KEY  # the Dict entry GymEnv renames
_GYM_RENAMED = "observation"  # ... to this (TorchRL's name for a lone state vector)


class CarriedStateCheck(Transform):
    """Fail a step whose input holds a ``("next", key)`` the env will not carry to the next step.

    A recurrent policy writes its next state as ``("next", "recurrent_state")``; TorchRL's
    ``step_mdp`` keeps only the entries of the env's observation, done and reward specs, so
    without a ``TensorDictPrimer`` for the key the state is dropped and the policy starts
    from zeros every step, silently. This transform raises ``ValueError`` instead, naming the
    keys and the fix. It reads the specs of the env holding it, so primers appended after
    it count.
    """

    def __init__(self) -> None:
        super().__init__(in_keys=[], out_keys=[])

    def _reset(self, tensordict: Any, tensordict_reset: Any) -> Any:
        return tensordict_reset

    def _step(self, tensordict: Any, next_tensordict: Any) -> Any:
        env = self.container
        if env is None:
            return next_tensordict
        carried = {*env.full_observation_spec.keys(True, True), *env.full_done_spec.keys(True, True),
                   *env.full_reward_spec.keys(True, True)}
        dropped = [k for k in next_tensordict.keys(True, True) if k not in carried]
        if dropped:
            raise ValueError(
                f"tensordict holds {[('next', k) if isinstance(k, str) else ('next', *k) for k in dropped]}, "
                f"which this env does not carry to the next step (no TensorDictPrimer for it): a "
                f"recurrent policy would start from a zero state every step. Build the env with "
                f"torchrl_env(env_id, policy=policy), or append "
                f"torchrl.modules.utils.get_primers_from_module(policy); "
                f"check_carried_state=False turns this check off."
            )
        return next_tensordict

    def forward(self, tensordict: Any) -> Any:
        return tensordict


def _renames(names: Sequence[str], wanted: dict[str, str]) -> list[tuple[str, str]]:
    """``wanted`` (current name -> new name) as renames one at a time, none onto a name in use.

    Raises:
        ValueError: a new name is held by an entry that is not renamed away.
    """
    current = set(names)
    pending = {src: dst for src, dst in wanted.items() if src != dst}
    order = []
    while pending:
        free = [src for src, dst in pending.items() if dst not in current]
        if not free:
            clash = {dst: src for src, dst in pending.items()}
            raise ValueError(f"observation_key/state_key {sorted(clash)} are taken by other entries of the "
                             f"env's observation {sorted(current)}; choose other keys.")
        src = free[0]
        order.append((src, pending.pop(src)))
        current = (current - {src}) | {order[-1][1]}
    return order


def torchrl_env(
    env_id: str | gym.Env | gym.vector.VectorEnv,
    *,
    policy: Any = None,
    transforms: Sequence[Transform] = (),
    image_key: str | None = None,
    observation_key: str = OBSERVATION_KEY,
    state_key: str = ENV_STATE_KEY,
    check_carried_state: bool = True,
    gym_env_kwargs: dict[str, Any] | None = None,
    **env_kwargs: Any,
) -> TransformedEnv:
    """A TorchRL env of ``env_id`` whose keys are the ones a guardian reads.

    ``TransformedEnv(GymEnv(env_id, **env_kwargs), Compose(renames, InitTracker(), primer,
    *transforms, CarriedStateCheck()))``:

    - the image entry (``"raycast"`` for CanyonRun, ``"image"`` for ForestTarget) becomes
      ``observation_key`` and the ``"state"`` vector ``state_key`` (GymEnv's own rename of
      ``"state"`` to ``"observation"`` undone first);
    - ``"is_init"`` marks each episode's first step;
    - with ``policy``, the primers of :func:`policy_primers` add its zero states at reset
      and carry the next ones from step to step, and its ``in_keys`` are checked against
      what the env provides.

    Args:
        env_id: a gymnasium id (``guardian_policy/CanyonRun-v0``,
            ``guardian_policy/ForestTarget-v0``, or one of yours) with a Dict observation of
            one ``(C, H, W)`` image and optionally a ``"state"`` vector; or a gymnasium env
            already made (wrapped as it is, by TorchRL's ``GymWrapper``; ``env_kwargs``
            must then be empty); or a gymnasium ``VectorEnv`` of ``N`` such envs with
            ``autoreset_mode=DISABLED`` (e.g. ``canyon_vector_env(N, "disabled")``): one
            TorchRL env of batch size ``(N,)``, every key above with a leading ``N``, the
            ended sub-envs reset by TorchRL's ``"_reset"`` mask.

    Keyword Args:
        policy: the TensorDict module to be flown (duck-typed: the ``make_tensordict_primer()``
            of it and its submodules, and its ``in_keys``, are used where present).
        transforms: more TorchRL transforms, appended after the primer.
        image_key: the Dict entry holding the image (None: the one entry shaped (C, H, W)).
        observation_key, state_key: the names given to the image and the state vector.
        check_carried_state: append :class:`CarriedStateCheck` (a step fails when the policy
            writes a ``("next", key)`` the env would drop between steps).
        gym_env_kwargs: options of TorchRL's ``GymEnv`` itself (``device``, ``frame_skip``, ...).
        **env_kwargs: passed to ``gymnasium.make`` (e.g. ``resolution=(36, 64)``).

    Returns:
        the ``TransformedEnv`` (batch size ``()``, ``(N,)`` for a vector env;
        ``env.rollout(n, policy)`` flies it).

    Raises:
        ValueError: no single image entry, a key clash, a vector env that resets itself
            (autoreset mode other than ``DISABLED``), or ``policy`` reads a key the env does
            not provide (the message lists what it provides).

    Examples:
        >>> from guardian_policy.envs import CANYON_RUN_ID, torchrl_env
        >>> from guardian_policy.policies import GuardianPolicy
        >>> policy = GuardianPolicy.from_pretrained("canyon_cfc").eval()
        >>> env = torchrl_env(CANYON_RUN_ID, policy=policy)
        >>> env.set_seed(0)  # doctest: +SKIP
        >>> td = env.rollout(20, policy)  # doctest: +SKIP
        >>> td["observation"].shape, td["state"].shape, td["action"].shape  # doctest: +SKIP
        (torch.Size([20, 3, 19, 33]), torch.Size([20, 9]), torch.Size([20, 2]))
    """
    made = (gym.Env, gym.vector.VectorEnv)
    if not isinstance(env_id, (str, *made)):
        raise TypeError(f"env_id must be a gymnasium id (str), env or VectorEnv. Got {type(env_id).__name__}.")
    vector = isinstance(env_id, gym.vector.VectorEnv)
    if vector and getattr(env_id, "autoreset_mode", None) != gym.vector.AutoresetMode.DISABLED:
        # TorchRL resets ended envs itself (by "_reset" mask); an env that also resets them
        # would drop each episode's last observation
        raise ValueError(f"a VectorEnv must have autoreset_mode=DISABLED for TorchRL. Got "
                         f"{getattr(env_id, 'autoreset_mode', None)!r} ({type(env_id).__name__}).")
    if isinstance(env_id, made) and env_kwargs:
        raise ValueError(f"env_kwargs apply to a gymnasium id; env_id is an env already made. "
                         f"Got {sorted(env_kwargs)}.")
    for name, value in (("observation_key", observation_key), ("state_key", state_key)):
        if not (isinstance(value, str) and value and value != "next"):
            raise ValueError(f"{name} must be a non-empty key other than 'next'. Got {value!r}.")
    if observation_key == state_key:
        raise ValueError(f"observation_key and state_key must differ. Got {observation_key!r} for both.")
    transforms = list(transforms)
    for t in transforms:
        if not isinstance(t, Transform):
            raise TypeError(f"transforms must be TorchRL Transforms. Got {type(t).__name__}.")
    if isinstance(env_id, made):
        base = GymWrapper(env_id, **(gym_env_kwargs or {}))
        # a vector env's EnvSpec is its sub-envs' (gymnasium's SyncVectorEnv carries none)
        spec = env_id.spec or getattr(next(iter(getattr(env_id, "envs", [])), None), "spec", None)
        env_id = getattr(spec, "id", None) or type(env_id.unwrapped).__name__
    else:
        base = GymEnv(env_id, **(gym_env_kwargs or {}), **env_kwargs)
    space = base._env.single_observation_space if vector else base._env.observation_space
    if not isinstance(space, gym.spaces.Dict):
        raise ValueError(f"env_id must name an env with a Dict observation (an image and a state vector). "
                         f"{env_id!r} has {space}.")
    image = image_entry(space, image_key, env_id)
    # GymEnv's rename, as it decides it (see torchrl.envs.libs.gym)
    renamed_state = _GYM_STATE in space.spaces and _GYM_RENAMED not in space.spaces

    def torchrl_name(k: str) -> str:
        return _GYM_RENAMED if (renamed_state and k == _GYM_STATE) else k

    wanted = {torchrl_name(image): observation_key}
    if _GYM_STATE in space.spaces and image != _GYM_STATE:
        wanted[torchrl_name(_GYM_STATE)] = state_key
    steps: list[Transform] = [RenameTransform([src], [dst], create_copy=False)
                              for src, dst in _renames([torchrl_name(k) for k in space.spaces], wanted)]
    steps.append(InitTracker())
    steps.extend(policy_primers(policy))
    steps.extend(transforms)
    if check_carried_state:
        steps.append(CarriedStateCheck())
    env = TransformedEnv(base, Compose(*steps))
    if policy is not None:
        _check_policy_keys(env, policy)
    return env


def policy_primers(policy: Any) -> list[Transform]:
    """The ``TensorDictPrimer`` of each module of ``policy`` that owns state, one per key.

    The modules are ``policy`` and its submodules with a ``make_tensordict_primer()`` (what
    ``torchrl.modules.utils.get_primers_from_module`` collects); a policy that is not a
    ``torch.nn.Module`` counts alone. None or no such module: ``[]``.

    Raises:
        ValueError: two modules prime the same key (they would overwrite each other's state;
            give one of them its own key, e.g. ``GuardianPolicy.recurrent_state_key``).
    """
    if policy is None:
        return []
    owners = (list(policy.modules()) if isinstance(policy, torch.nn.Module) else [policy])
    primers, seen = [], {}
    for owner in owners:
        make = getattr(owner, "make_tensordict_primer", None)
        if not callable(make):
            continue
        primer = make()
        for key in primer.primers.keys(True, True):
            if key in seen:
                raise ValueError(f"{type(seen[key]).__name__} and {type(owner).__name__} both prime "
                                 f"{key!r}: two states under one key. Give one of them its own key.")
            seen[key] = owner
        primers.append(primer)
    return primers


def _check_policy_keys(env: EnvBase, policy: Any) -> None:
    """Every key ``policy`` reads must be one the env provides (``"next"`` keys aside)."""
    provided = {*env.full_observation_spec.keys(True, True), *env.full_state_spec.keys(True, True),
                *env.full_action_spec.keys(True, True)}
    reads = [unravel_key(k) for k in getattr(policy, "in_keys", ())]
    missing = [k for k in reads if k not in provided and not (isinstance(k, tuple) and k[0] == "next")]
    if missing:
        raise ValueError(f"policy reads {missing}, which the env does not provide: it has "
                         f"{sorted(map(str, provided))}. Set observation_key / state_key to the policy's "
                         f"keys; a recurrent state comes from the policy's primers (policy_primers).")
