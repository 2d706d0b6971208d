"""The flights closed-loop fine-tuning learns from: the teacher's label, the critic's privileged
state, the fine-tuning reward and a resumable stream of world seeds, as observation entries.

:class:`TeacherFlights` wraps one gymnasium env (built by ``gymnasium.make``, so that its
:class:`~guardian_policy.envs.EnvSpec` names its expert and privileged state) and adds to its
Dict observation:

=======================  ==================  ==================================================
entry                    shape               what
=======================  ==================  ==================================================
``"teacher_action"``     (A,) float32        the privileged expert's action for this frame
                                             (the expert flies in the student's shadow, as in
                                             DAgger relabelling); only ``with_teacher``
``"privileged_state"``   (P,) float32        ``EnvSpec.privileged_state(info)``; the env's
                                             ``"state"`` vector where the spec has none
``"flight"``             (1,) int64          the index ``k`` of the flight in the seed stream
=======================  ==================  ==================================================

The guardian reads none of them: only the critic and the teacher-guidance loss do.

Seeds: the ``k``-th flight of the stream flies world seed ``first_seed + k``; worker ``w`` of
``W`` flies ``k = w, w + W, w + 2W, ...`` so the workers never share a world. A resumed run
restarts each worker at the flight it was flying when the checkpoint was written.

Reward (the fine-tuning reward, not the one the model cards report): the env's own reward
minus ``crash_penalty`` on the step that crashes (``info["crash"]``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from guardian_policy.envs.spec import find_env_spec, resolve
from guardian_policy.keys import ENV_STATE_KEY
from guardian_policy.pilots import make_expert
from guardian_policy.utils.checks import check_real

TEACHER_KEY = "teacher_action"
PRIVILEGED_KEY = "privileged_state"
FLIGHT_KEY = "flight"


class TeacherFlights(gym.Wrapper):
    """One env of the fine-tuner's collector (see the module docstring for what it adds).

    Args:
        env: a gymnasium env made by ``gymnasium.make`` with a Dict observation and a
            registered :class:`~guardian_policy.envs.EnvSpec` naming an expert.

    Keyword Args:
        first_seed: world seed of flight 0.
        worker, workers: this env's slot ``w`` and the number of slots ``W``.
        start_flight: the first flight index this env flies (``w`` for a new run).
        crash_penalty: subtracted from the reward of a crashing step (>= 0).
        with_teacher: label every frame with the expert's action (``"teacher_action"``);
            off, the expert is not run (it costs about 40% of a CanyonRun step).

    Raises:
        ValueError: no Dict observation, no expert, a bad seed or slot.
    """

    def __init__(self, env: gym.Env, *, first_seed: int, worker: int = 0, workers: int = 1,
                 start_flight: int | None = None, crash_penalty: float = 0.0,
                 with_teacher: bool = True) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict):
            raise ValueError(f"env must have a Dict observation (an image and a state vector). Got {space}.")
        if not (isinstance(workers, int) and workers >= 1 and isinstance(worker, int) and 0 <= worker < workers):
            raise ValueError(f"worker must be in [0, workers). Got worker={worker!r}, workers={workers!r}.")
        start = worker if start_flight is None else int(start_flight)
        if start < 0 or start % workers != worker:
            raise ValueError(f"start_flight must be a flight of worker {worker} of {workers} "
                             f"(k = {worker} mod {workers}). Got {start_flight!r}.")
        if not (isinstance(first_seed, int) and first_seed >= 0):
            raise ValueError(f"first_seed must be a non-negative integer. Got {first_seed!r}.")
        self.first_seed, self.workers = first_seed, workers
        self.crash_penalty = check_real("crash_penalty", crash_penalty, 0.0)
        self._next_flight = start
        self.flight = -1
        self.expert = make_expert(env) if with_teacher else None
        self._spec = spec = find_env_spec(getattr(env.spec, "id", None))
        self._privileged = None if spec is None or spec.privileged_state is None else resolve(spec.privileged_state)
        if self._privileged is None and ENV_STATE_KEY not in space.spaces:
            raise ValueError(f"env has neither an EnvSpec.privileged_state nor a {ENV_STATE_KEY!r} entry "
                             "for the critic to read.")
        size = (space.spaces[ENV_STATE_KEY].shape[0] if self._privileged is None
                else int(np.asarray(self._privileged(env.reset(seed=first_seed)[1])).shape[0]))
        action = env.action_space
        added = {PRIVILEGED_KEY: gym.spaces.Box(-np.inf, np.inf, (size,), np.float32),
                 FLIGHT_KEY: gym.spaces.Box(0, np.iinfo(np.int64).max, (1,), np.int64)}
        if with_teacher:
            added[TEACHER_KEY] = gym.spaces.Box(action.low, action.high, action.shape, np.float32)
        self.observation_space = gym.spaces.Dict({**space.spaces, **added})

    def _add(self, obs: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
        privileged = (obs[ENV_STATE_KEY] if self._privileged is None else self._privileged(info))
        out = {**obs, PRIVILEGED_KEY: np.asarray(privileged, np.float32),
               FLIGHT_KEY: np.array([self.flight], np.int64)}
        if self.expert is not None:
            out[TEACHER_KEY] = np.asarray(self.expert.act(obs, info), np.float32).reshape(self.env.action_space.shape)
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Fly the next flight of this worker's stream (``seed`` is ignored: the stream decides)."""
        del seed
        self.flight = self._next_flight
        self._next_flight += self.workers
        world = self.first_seed + self.flight
        if options is None and self._spec is not None:
            options = self._spec.options_for(world)
        obs, info = self.env.reset(seed=world, options=options)
        if self.expert is not None:
            self.expert.reset(seed=world)
        return self._add(obs, info), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if info.get("crash", False):
            reward = float(reward) - self.crash_penalty
        return self._add(obs, info), float(reward), terminated, truncated, info
