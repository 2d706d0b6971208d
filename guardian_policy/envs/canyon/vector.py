"""CanyonRun as one gymnasium ``VectorEnv``: ``N`` aircraft in one process, one Python loop."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
from guardian_policy.envs.canyon.spec import IMAGE_KEY
from guardian_policy.keys import ENV_STATE_KEY

_TIMING_KEYS = ("fdm", "raycast", "steps", "reset", "resets")


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    """``mode`` as the enum: the enum itself, its value (``"NextStep"``) or its name
    (``"next_step"``, any case); ``SAME_STEP`` is not offered (it drops the last frame's
    observation into the info)."""
    for m in (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED):
        if mode is m or (isinstance(mode, str) and mode.lower() in (m.value.lower(), m.name.lower())):
            return m
    raise ValueError(f"autoreset_mode must be AutoresetMode.NEXT_STEP or DISABLED (or 'next_step', "
                     f"'disabled'). Got {mode!r}.")


class CanyonVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` CanyonRun flights stepped together, bit-identical to as many single envs.

    ## Description

    Each sub-env is a :class:`~guardian_policy.envs.canyon.canyon_run.CanyonRunEnv` with its
    own JSBSim FDM and its own seeded canyon and Embree scene, built exactly as the single
    env builds them; the vector env steps all of them in one loop and writes observations,
    rewards and flags straight into batched arrays (no sub-process, no per-env
    ``gymnasium`` wrapper stack). Sub-env ``i`` with seed ``k`` flies, step by step and bit
    for bit, the flight of ``CanyonRunEnv`` reset with seed ``k`` and given the same
    actions (same machine).

    ## Action Space

    ``Box(-1, 1, (num_envs, 2), float32)``: one stick ``(roll, pitch)`` per sub-env (see
    the single env).

    ## Observation Space

    ``Dict``: ``"raycast"`` ``Box(0, 1, (num_envs, 3, rows, cols), float32)`` and
    ``"state"`` ``Box(-10, 10, (num_envs, 9), float32)``, the single env's spaces batched.

    ## Rewards, Starting State, Episode End

    As the single env, per sub-env. ``rewards`` float64 ``(num_envs,)``, ``terminations``
    and ``truncations`` bool ``(num_envs,)``.

    ## Info

    The single env's keys, batched as gymnasium's vector envs batch them
    (``VectorEnv._add_info``): ``info[key]`` an array over the sub-envs (object dtype for
    strings and for shapes that vary), ``info["_" + key]`` a bool mask of the sub-envs that
    reported ``key``; ``info["gaze_targets"]`` is a dict batched the same way (a target
    out of view is masked out).

    With ``infos=False`` ``reset`` and ``step`` return an empty info dict and the sub-envs'
    info is not built (about a fifth of a step's cost: the gaze targets' projection, the
    centerline ahead, the batching), for a consumer that reads none, such as TorchRL's
    ``GymWrapper`` of a ``DISABLED`` vector env. Observations, rewards and flags are the
    same either way.

    ## Autoreset

    ``autoreset_mode``, gymnasium's two conventions that keep every step's observation:

    - ``AutoresetMode.NEXT_STEP`` (the default, gymnasium 1.x's): the step after a sub-env
      terminates or truncates resets it instead of stepping it; that step's action for it
      is ignored, it returns the reset observation and info, reward 0 and both flags
      ``False``. The reset draws the next canyon seed from the sub-env's generator, as
      ``CanyonRunEnv.reset()`` without a seed does.
    - ``AutoresetMode.DISABLED`` (TorchRL's convention: its ``GymWrapper`` takes the env as
      one batched TorchRL env): the caller resets the sub-envs that ended with
      ``reset(options={"reset_mask": mask})`` (``mask`` bool ``(num_envs,)``), which resets
      those alone (their seeds: the entries of ``seed`` at the masked places) and returns
      the others' last observations unchanged, and the info of the reset ones. Stepping a
      sub-env that ended and was not reset raises ``RuntimeError``.

    ## Arguments

    ```python
    canyon_vector_env(num_envs, autoreset_mode=AutoresetMode.NEXT_STEP, infos=True, **kwargs)
    # kwargs: CanyonRunEnv's arguments
    gymnasium.make_vec("guardian_policy/CanyonRun-v0", num_envs, vectorization_mode="vector_entry_point")
    ```

    ## Notes

    - ``reset(seed=k)`` seeds sub-env ``i`` with ``k + i``; ``reset(seed=[k0, k1, ...])``
      gives each its own; ``reset(seed=None)`` draws every canyon from the sub-envs'
      generators.
    - Ray casting: one Embree call per sub-env and step, each against its own world's
      scene. One call over a merged scene of all worlds (translated apart) would round
      the translated float32 vertices and ray origins differently and change hits, so it
      would not be bit-identical to the single env. ``embreex`` traces rays one by one
      (``rtcIntersect1``), about 0.1 us a ray however many a call carries, so a merged
      call would save only the per-call overhead.
    - ``timing`` sums the sub-envs' ``timing`` (FDM and ray-casting seconds, steps).
    - ``envs`` lists the sub-envs (read-only use: their worlds, aircraft and casters).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 infos: bool = True, **kwargs: Any) -> None:
        if not (isinstance(num_envs, int | np.integer) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer. Got {num_envs!r}.")
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        if not isinstance(infos, bool):
            raise ValueError(f"infos must be True or False. Got {infos!r}.")
        self.infos = infos
        if kwargs.get("render_mode") is not None:
            raise ValueError(f"render_mode must be None for the vector env. Got "
                             f"{kwargs['render_mode']!r}; render a single CanyonRunEnv instead.")
        self.num_envs = int(num_envs)
        self.envs = [CanyonRunEnv(**kwargs) for _ in range(self.num_envs)]
        first = self.envs[0]
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.metadata = {**self.metadata, "render_fps": first.metadata["render_fps"],
                         "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.spec = None
        rows, cols = first.caster.rows, first.caster.cols
        self._raycast = np.zeros((self.num_envs, 3, rows, cols), dtype=np.float32)
        self._state = np.zeros((self.num_envs, len(first.observation_space[ENV_STATE_KEY].low)),
                               dtype=np.float32)
        self._rewards = np.zeros(self.num_envs)
        self._terminations = np.zeros(self.num_envs, dtype=bool)
        self._truncations = np.zeros(self.num_envs, dtype=bool)
        # ended on the last step and not reset since: NEXT_STEP resets these on the next
        # step, DISABLED refuses to step them
        self._ended = np.zeros(self.num_envs, dtype=bool)

    @property
    def dt(self) -> float:
        """Control period (s) of every sub-env."""
        return self.envs[0].dt

    @property
    def timing(self) -> dict[str, float]:
        """The sub-envs' ``timing`` summed (seconds in the FDM, the ray casting, ...)."""
        return {k: sum(e.timing[k] for e in self.envs) for k in _TIMING_KEYS}

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be None, an int or a list of num_envs = {self.num_envs} "
                             f"seeds. Got a list of {len(seeds)}.")
        return seeds

    def _observations(self) -> dict[str, np.ndarray]:
        # copies: the caller owns the batch it is given, as with gymnasium's own vector envs
        return {IMAGE_KEY: self._raycast.copy(), ENV_STATE_KEY: self._state.copy()}

    def _put(self, i: int, obs: dict[str, np.ndarray]) -> None:
        self._raycast[i] = obs[IMAGE_KEY]
        self._state[i] = obs[ENV_STATE_KEY]

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset every sub-env (seeds as in Notes), or with ``options["reset_mask"]`` those
        it marks (``AutoresetMode.DISABLED`` only); returns the batched ``(obs, info)``."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        elif self.autoreset_mode != AutoresetMode.DISABLED:
            raise ValueError(f"options['reset_mask'] needs autoreset_mode=DISABLED. This env's "
                             f"autoreset_mode is {self.autoreset_mode.value!r}.")
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
                  and mask.shape == (self.num_envs,) and mask.any()):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) "
                             f"with at least one True. Got {mask!r}.")
        infos: dict[str, Any] = {}
        for i, (env, s) in enumerate(zip(self.envs, self._seeds(seed), strict=True)):
            if mask[i]:
                obs, info = env.reset(seed=s, options=options or None)
                self._put(i, obs)
                if self.infos:
                    infos = self._add_info(infos, info, i)
        self._ended[mask] = False
        return self._observations(), infos

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Step every sub-env with its row of ``actions`` ``(num_envs, 2)`` (NEXT_STEP
        autoreset: a sub-env that ended on the previous step is reset instead; DISABLED: one
        that ended must have been reset by ``reset(options={"reset_mask": ...})``)."""
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2). Got "
                             f"{actions.shape}.")
        if self.envs[0].world is None:
            raise RuntimeError("CanyonVectorEnv.reset must be called before step().")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise RuntimeError(f"sub-envs {np.flatnonzero(self._ended).tolist()} ended and were not "
                               f"reset: call reset(options={{'reset_mask': mask}}) for them first "
                               f"(autoreset_mode=DISABLED).")
        infos: dict[str, Any] = {}
        rewards, terms, truncs = self._rewards, self._terminations, self._truncations
        for i, env in enumerate(self.envs):
            if self._ended[i]:  # NEXT_STEP: this step resets it instead
                obs, info = env.reset()
                rewards[i], terms[i], truncs[i] = 0.0, False, False
            else:
                rewards[i], terms[i], truncs[i] = env._advance(actions[i])
                # an FDM failure keeps the last observation (the single env's rule)
                obs = env._observation() if env._crash_cause != "fdm" else env._last_obs
                info = env._info() if self.infos else None
            self._put(i, obs)
            if self.infos:
                infos = self._add_info(infos, info, i)
        self._ended[:] = terms | truncs
        return (self._observations(), rewards.copy(), terms.copy(), truncs.copy(), infos)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()


def canyon_vector_env(num_envs: int, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                      infos: bool = True, **kwargs: Any) -> CanyonVectorEnv:
    """A :class:`CanyonVectorEnv` of ``num_envs`` CanyonRun flights.

    Args:
        num_envs: sub-envs (aircraft) stepped together.
        autoreset_mode: ``NEXT_STEP`` (gymnasium's default) or ``DISABLED`` (TorchRL's: the
            caller resets ended sub-envs by mask); see the class's Autoreset.
        infos: build and return the sub-envs' info (False: empty info dicts, about a fifth
            cheaper; see the class's Info).
        **kwargs: :class:`~guardian_policy.envs.canyon.canyon_run.CanyonRunEnv`'s arguments
            (``mode``, ``aircraft``, ``control_rate``, ...), the same for every sub-env.
    """
    return CanyonVectorEnv(num_envs, autoreset_mode, infos, **kwargs)

