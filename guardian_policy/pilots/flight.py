"""The flight loop: every flight the package flies goes through :func:`fly_lockstep`.

One or many envs step in lockstep: a *controller* decides every active env's action at
once (a batched shared-autonomy policy runs once per step for all of them), each env then
steps, and ``on_step`` sees each env's :class:`Transition`. :func:`fly` is its one-pilot,
one-env form. What callers add they add through the controller and ``on_step``: the
experiment its gates' bookkeeping and the flight video, a recording its dataset frames,
``play`` its window and real-time pacing, system identification its excitation log.

An episode record (:func:`episode_record`) holds the common figures (``seed``,
``reward``, ``steps``, ``crash``, ``crash_cause``) and then the env's own fields: those
its :class:`~guardian_policy.envs.EnvSpec`'s ``record_fields`` returns, or, where the env
registered none, each entry of :data:`INFO_FIELDS` that the last step's ``info`` carries,
so an env declares its figures by its info and this loop names no env.

======================  ======================  =====  ======================================
record key              info key                type   reported by
======================  ======================  =====  ======================================
``caught``              ``waypoints_caught``    int    CanyonRun: waypoints caught
``total``               ``waypoints_total``     int    CanyonRun: waypoints in the canyon
``distance``            ``distance``            float  CanyonRun: metres along the centerline
``success``             ``success``             bool   ForestTarget: reached the chair
``max_deviation``       ``max_deviation``       float  ForestTarget: the paper's max(d) (m),
                                                       from the straight start -> chair line
``max_speed``           ``max_speed``           float  ForestTarget: the paper's max(v) (m/s)
``distance_to_target``  ``distance_to_target``  float  ForestTarget: metres left to the chair
``time``                ``time``                float  ForestTarget: flight time (s)
``start``               ``start_index``         int    ForestTarget: start point 0-3
``season``              ``season``              str    ForestTarget: the forest's palette
======================  ======================  =====  ======================================
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from guardian_policy.envs.spec import EnvSpec, find_env_spec, made_env_id, resolve
from guardian_policy.pilots.base import GazeSample
from guardian_policy.pilots.registry import reset_pilot

_NO_GAZE = GazeSample(0.0, float("nan"), float("nan"), False)

#: ``(record key, info key, type)``: recorded from the last step's info when it holds the key.
INFO_FIELDS: tuple[tuple[str, str, type], ...] = (
    ("caught", "waypoints_caught", int),
    ("total", "waypoints_total", int),
    ("distance", "distance", float),
    ("success", "success", bool),
    ("max_deviation", "max_deviation", float),
    ("max_speed", "max_speed", float),
    ("distance_to_target", "distance_to_target", float),
    ("time", "time", float),
    ("start", "start_index", int),
    ("season", "season", str),
)


def info_figures(info: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`INFO_FIELDS` entries ``info`` reports, as record key -> plain Python value."""
    return {key: kind(info[src]) for key, src, kind in INFO_FIELDS if src in info}


def env_fields(spec: EnvSpec | None, info: Mapping[str, Any]) -> dict[str, Any]:
    """The env's fields of an episode record from the last step's ``info``: ``spec``'s
    ``record_fields``, or else (no record, or a record without them) :func:`info_figures`."""
    if spec is None or spec.record_fields is None:
        return info_figures(info)
    return dict(resolve(spec.record_fields)(info))


class Transition(NamedTuple):
    """One control step of one env, as :func:`fly_lockstep` hands it to ``on_step``."""

    step: int
    observation: Any
    info: dict
    action: np.ndarray
    reward: float
    next_observation: Any
    next_info: dict
    terminated: bool
    truncated: bool


@dataclass
class Flight:
    """One env's flight so far: world ``seed``, summed ``reward``, control ``steps``, the
    last step's ``info`` (the reset's before the first step) and whether it has ended."""

    seed: int
    info: dict
    reward: float = 0.0
    steps: int = 0
    done: bool = False


class FlightStopped(Exception):
    """``should_stop`` ended the flights before their envs did; ``flights`` holds them as
    far as they went (a recording drops them, ``play`` reports them)."""

    def __init__(self, flights: list[Flight]) -> None:
        super().__init__(f"stopped after {max((f.steps for f in flights), default=0)} steps")
        self.flights = flights


class Controller(Protocol):
    """Who decides the actions of a lockstep batch of ``N`` envs."""

    def reset(self, seeds: Sequence[int]) -> None:
        """New flights from world ``seeds`` (N,), after every env's reset."""

    def act(self, observations: list[Any], infos: list[dict], active: np.ndarray) -> np.ndarray:
        """Actions ``(N, A)`` for the envs' current ``observations`` and ``infos`` (N each);
        rows where ``active`` (N,) bool is False (ended flights) are not used."""


def fly_lockstep(controller: Controller, envs: Sequence[Any], seeds: Sequence[int], *,
                 options: Sequence[Mapping[str, Any] | None] | None = None,
                 max_steps: int | None = None, should_stop: Callable[[], bool] | None = None,
                 on_step: Callable[[int, Transition], None] | None = None) -> list[Flight]:
    """Fly ``envs[i]`` from world ``seeds[i]`` side by side until every flight has ended.

    Each step, ``controller.act`` decides all active envs' actions at once; then each
    active env steps in index order and ``on_step(i, transition)`` is called for it. A
    flight ends when its env terminates or truncates, or after ``max_steps`` steps.

    Args:
        controller: ``reset(seeds)`` and ``act(observations, infos, active) -> (N, A)``
            (:class:`Controller`).
        envs: N gymnasium envs, one per flight.
        seeds: N world seeds of ``env.reset``.

    Keyword Args:
        options: N ``env.reset`` options (an entry None: none passed); None: none for any.
        max_steps: end each flight after this many steps (None: the env decides).
        should_stop: asked before every step; True raises :class:`FlightStopped`.
        on_step: called after each env's step with its index and :class:`Transition`.

    Returns:
        The N :class:`Flight` records, in ``envs`` order.

    Raises:
        ValueError: ``envs``, ``seeds`` and ``options`` of different lengths, no env, or a
            ``max_steps`` that is not a positive int.
        FlightStopped: ``should_stop`` returned True before the flights ended.
    """
    n = len(envs)
    opts = [None] * n if options is None else list(options)
    if n == 0 or len(seeds) != n or len(opts) != n:
        raise ValueError(f"envs, seeds and options must have one entry per flight (at least one). "
                         f"Got {n} envs, {len(seeds)} seeds, {len(opts)} options.")
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"max_steps must be a positive int or None. Got {max_steps!r}.")
    for k, o in enumerate(opts):
        if o is not None and not isinstance(o, Mapping):
            raise TypeError(f"options[{k}] must be a dict of env.reset options or None. Got {type(o).__name__}.")
    observations, flights = [], []
    for env, seed, o in zip(envs, seeds, opts, strict=True):
        obs, info = env.reset(seed=int(seed)) if o is None else env.reset(seed=int(seed), options=dict(o))
        observations.append(obs)
        flights.append(Flight(int(seed), info))
    controller.reset([f.seed for f in flights])
    active = np.ones(n, dtype=bool)
    step = 0
    while active.any():
        if should_stop is not None and should_stop():
            raise FlightStopped(flights)
        infos = [f.info for f in flights]
        actions = controller.act(observations, infos, active)
        for i in np.flatnonzero(active):
            flight = flights[i]
            action = actions[i]
            next_obs, reward, terminated, truncated, next_info = envs[i].step(action)
            flight.reward += float(reward)
            flight.steps += 1
            if on_step is not None:
                on_step(int(i), Transition(step, observations[i], flight.info, action, float(reward), next_obs,
                                           next_info, bool(terminated), bool(truncated)))
            observations[i], flight.info = next_obs, next_info
            flight.done = bool(terminated or truncated) or (max_steps is not None and flight.steps >= max_steps)
            active[i] = not flight.done
        step += 1
    return flights


def episode_record(flight: Flight, spec: EnvSpec | None) -> dict[str, Any]:
    """The episode record every evaluator and report shares: ``seed``, ``reward``,
    ``steps``, ``crash``, ``crash_cause``, then the env's fields (:func:`env_fields`)."""
    info = flight.info
    return {
        "seed": flight.seed,
        "reward": flight.reward,
        "steps": flight.steps,
        "crash": bool(info.get("crash", False)),
        "crash_cause": str(info.get("crash_cause", "") or ""),
        **env_fields(spec, info),
    }


class _PilotController:
    """One pilot as a controller of one env, keeping what :func:`fly` reports of it."""

    def __init__(self, pilot: Any, dt: float, trace: bool) -> None:
        self.pilot, self.dt = pilot, dt
        self.log: dict[str, list] | None = (
            {"t": [], "action": [], "gaze": [], "distracted": [], "position": []} if trace else None)
        self.steps = self.distracted = 0

    def reset(self, seeds: Sequence[int]) -> None:
        reset_pilot(self.pilot, int(seeds[0]))

    def act(self, observations: list[Any], infos: list[dict], active: np.ndarray) -> np.ndarray:
        action = np.asarray(self.pilot.act(observations[0], infos[0]), dtype=np.float32)
        is_distracted = bool(getattr(self.pilot, "distracted", False))
        self.distracted += is_distracted
        if self.log is not None:
            t = self.steps * self.dt
            # scripted experts have no eyes: their gaze is an invalid sample
            g = self.pilot.gaze(t) if hasattr(self.pilot, "gaze") else _NO_GAZE
            self.log["t"].append(t)
            self.log["action"].append(action.astype(float))
            self.log["gaze"].append((g.x, g.y, g.valid))
            self.log["distracted"].append(is_distracted)
            self.log["position"].append(np.asarray(infos[0].get("position", np.full(3, np.nan)), dtype=float))
        self.steps += 1
        return action[None]


def fly(pilot: Any, env: Any, seed: int, *, options: Mapping[str, Any] | None = None,
        trace: bool = False, on_step: Callable[[Transition], None] | None = None,
        max_steps: int | None = None, should_stop: Callable[[], bool] | None = None,
        ) -> tuple[dict[str, Any], dict | None]:
    """Fly ``pilot`` (``reset(seed)``, ``act(obs, info)``) in ``env`` from world ``seed``:
    :func:`fly_lockstep` with one env.

    Args:
        pilot: anything with ``reset(seed)`` (or ``reset()``) and ``act(obs, info) -> action``.
        env: a gymnasium env.
        seed: the world seed of ``env.reset``.

    Keyword Args:
        options: ``env.reset`` options (e.g. ForestTarget's ``{"start": 2, "season":
            "winter"}``); None: none passed.
        trace: also return per-step arrays.
        on_step: called after every step with its :class:`Transition` (what an evaluator,
            a recording or an analysis collects beyond the record).
        max_steps: end the flight after this many steps (None: the env decides).
        should_stop: asked before every step; True raises :class:`FlightStopped`.

    Returns:
        ``(record, trace)``. ``record``: :func:`episode_record` (``seed``, ``reward``,
        ``steps``, ``crash``, ``crash_cause``, the env's fields: CanyonRun ``distance``,
        ``caught``, ``total``; ForestTarget ``success``, ``max_deviation``, ``max_speed``,
        ...), then ``distracted_fraction`` (share of steps the pilot reported
        ``distracted``).
        ``trace`` (with ``trace=True``): per-step arrays ``t`` (T,), ``action`` (T, A),
        ``gaze`` (T, 3) = (x, y, valid), ``distracted`` (T,), ``position`` (T, 3).
    """
    if options is not None and not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict of env.reset options or None. Got {type(options).__name__}.")
    controller = _PilotController(pilot, float(getattr(env.unwrapped, "dt", 0.05)), trace)
    each = None if on_step is None else (lambda _i, t: on_step(t))
    [flight] = fly_lockstep(controller, [env], [seed], options=[options], max_steps=max_steps,
                            should_stop=should_stop, on_step=each)
    record = {**episode_record(flight, find_env_spec(made_env_id(env))),
              "distracted_fraction": controller.distracted / max(flight.steps, 1)}
    log = controller.log
    return record, ({k: np.asarray(v) for k, v in log.items()} if log is not None else None)
