"""Fly the experiment's cells: one condition x one pilot profile x a range of seeds, in lockstep.

A cell's flights run side by side: one env and one pilot per seed, and one batched
:class:`~guardian_policy.coop.SharedAutonomyPolicy` for all of them, so the guardian, the
pilot-imitation network and the switch run once per step for the whole batch. Every
condition goes through the same shared-autonomy step; they differ only in who decides
``I``:

==========================  ===============================================================
condition                   authority
==========================  ===============================================================
``pilot_alone``             ``I = 0`` (the guardian computes but never acts)
``guardian_alone``          no pilot: the safe fallback hands the guardian every step
``attention_gated_gaze``    the paper's switch on the simulated pilot's gaze
``attention_gated_saliency``  the paper's switch on ``f_R``'s saliency center
``linear_blend``            ``u = (1 - alpha) u_R + alpha u_G`` at every step
``risk_filter``             ``I = 1`` while the time to collision < threshold (the ray
                            image's on CanyonRun, the nearest trees' on ForestTarget)
``random_gating``           ``I`` from a two-state Markov chain at the gaze condition's rate
``gaze_presence_gating``    the paper's switch with ``d_f = inf``: ``I = 1`` only while the
                            gaze is missing or off the image longer than ``max_stale_s``
``gaze_distance_only``      the paper's switch with ``stale="hold"``: stale gaze holds the
                            last decision, only the attention distance hands over
==========================  ===============================================================

The last two split the paper's switch into its two triggers: whether the pilot looks at
the scene at all, and whether where they look differs from where the guardian does.

Each flight yields one episode record (see :mod:`guardian_policy.experiment.results`).
What differs between envs (the image entry, reset options per seed, the record's env
fields, the time to collision) comes from the env's
:class:`~guardian_policy.envs.EnvSpec`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

from guardian_policy.coop.attention_sources import GazeAttention, SaliencyAttention
from guardian_policy.coop.gates import (
    ConstantGate,
    ObstacleTimeToCollisionGate,
    RandomGate,
    TimeToCollisionGate,
    blend_to_intervention,
)
from guardian_policy.coop.qp_layer import default_qp
from guardian_policy.coop.shared_autonomy import SharedAutonomyPolicy
from guardian_policy.coop.switch import InterventionSwitch, SwitchConfig
from guardian_policy.envs.spec import EnvSpec
from guardian_policy.experiment.config import ExperimentConfig
from guardian_policy.experiment.envs import experiment_env
from guardian_policy.keys import (
    CENTER_KEY,
    DISTANCE_KEY,
    FALLBACK_KEY,
    GUARDIAN_ACTION_KEY,
    INTERVENTION_KEY,
    IS_INIT_KEY,
    PILOT_ACTION_KEY,
    PILOT_CENTER_KEY,
    PILOT_GAZE_KEY,
    SALIENCY_KEY,
)
from guardian_policy.pilots import make_pilot
from guardian_policy.pilots.flight import Flight, Transition, episode_record, fly_lockstep
from guardian_policy.policies.modeling_guardian import GuardianPolicy
from guardian_policy.utils.env_ids import check_env_id

NO_PROFILE = "-"
"""Profile field of the guardian flying alone."""

STALE_RULE: dict[str, str] = {"gaze_distance_only": "hold"}
""":attr:`~guardian_policy.coop.switch.SwitchConfig.stale` of a condition's switch where it is
not the paper's ``"hand_over"`` (``gaze_presence_gating`` differs in its ``d_f``, the cell's)."""


@dataclass(frozen=True)
class Cell:
    """One batch of flights: a condition, a profile and seeds, with the gate's parameters."""

    condition: str
    profile: str
    seeds: tuple[int, ...]
    d_f: float
    params: tuple[tuple[str, float], ...] = ()
    """Gate parameters as sorted (name, value) pairs (hashable, picklable)."""
    tag: str = "main"
    """``main``, ``sweep`` or ``tune``: which table the records feed."""
    trace_seed: int | None = None
    """Keep the per-step timeline of this seed's flight."""
    round0_seed: int = 0
    """The seed of round 0 (a record's ``round`` is ``seed - round0_seed``)."""

    def param(self, name: str) -> float:
        return dict(self.params)[name]


@dataclass
class Models:
    """The networks a worker process loads once."""

    guardian: GuardianPolicy
    f_R: GuardianPolicy | None = None


_MODELS: dict[tuple[str, str | None], Models] = {}


def load_models(guardian: str, pilot_model: str | None) -> Models:
    """The guardian (and ``f_R``) by shipped name or path, cached per process."""
    key = (guardian, pilot_model)
    if key not in _MODELS:
        g = GuardianPolicy.from_pretrained(guardian).eval()
        f = GuardianPolicy.from_pretrained(pilot_model).eval() if pilot_model else None
        _MODELS[key] = Models(g, f)
    return _MODELS[key]


def make_env(cfg: ExperimentConfig, render: bool = False):
    """The experiment's env (no gymnasium checker: the runner feeds checked actions); its id
    must be registered (:func:`~guardian_policy.utils.env_ids.check_env_id`)."""
    import guardian_policy.envs  # noqa: F401  (registers the envs)
    check_env_id(cfg.env_id)

    kwargs = dict(cfg.env_kwargs)
    if render:
        kwargs["render_mode"] = "rgb_array"
    return gym.make(cfg.env_id, disable_env_checker=True, **kwargs)


def build_gate(cell: Cell, env: Any, dt: float, guardian_weight: float, ttc: str | None = "raycast") -> Any:
    """The baseline gate of ``cell.condition`` (None: the attention switch decides); ``ttc``
    is the env's kind of time to collision (:attr:`EnvSpec.ttc <guardian_policy.envs.EnvSpec>`)."""
    c = cell.condition
    if c == "pilot_alone":
        return ConstantGate(0.0)
    if c == "linear_blend":
        return ConstantGate(blend_to_intervention(cell.param("blend_alpha"), guardian_weight))
    if c == "risk_filter":
        if ttc == "obstacles":
            return ObstacleTimeToCollisionGate.for_env(env, cell.param("ttc_threshold_s"))
        return TimeToCollisionGate.for_env(env, cell.param("ttc_threshold_s"))
    if c == "random_gating":
        # one stream per (profile, seed): a flight draws the same wherever its seed is flown
        base = sum(map(ord, cell.profile)) * 1_000_003
        seeds = [(base + s) % (2**31) for s in cell.seeds]
        return RandomGate(cell.param("random_rate"), cell.param("random_mean_duration_s"), dt=dt, seed=seeds)
    return None


def build_policy(cfg: ExperimentConfig, cell: Cell, models: Models, env: Any) -> SharedAutonomyPolicy:
    """The shared-autonomy step every condition runs, with the cell's gate and attention source."""
    dt = float(env.unwrapped.dt)
    g = cfg.gating
    if cell.condition == "attention_gated_saliency":
        if models.f_R is None:
            raise ValueError("attention_gated_saliency needs pilot_model (the pilot-imitation network f_R).")
        attention: Any = SaliencyAttention(models.f_R)
    else:
        attention = GazeAttention()
    switch = InterventionSwitch(SwitchConfig(d_f=cell.d_f, d_off=g.d_off_ratio * cell.d_f,
                                             min_dwell_s=g.min_dwell_s, max_stale_s=g.max_stale_s, dt=dt,
                                             stale=STALE_RULE.get(cell.condition, "hand_over")))
    qp = default_qp(env.action_space, horizon=g.horizon, guardian_weight=g.guardian_weight)
    gate = build_gate(cell, env, dt, g.guardian_weight, experiment_env(cfg.env_id).ttc)
    return SharedAutonomyPolicy(models.guardian, attention, switch, qp, gate=gate)


def guardian_share(intervention: np.ndarray, guardian_weight: float) -> np.ndarray:
    """The guardian's share of the applied control, ``I Q_G / (Q_h + I Q_G)`` (model-free QP)."""
    w = intervention * guardian_weight
    return w / (1.0 + w)


class _Episode:
    """The experiment's running figures of one flight, beyond the flight loop's."""

    def __init__(self, trace: bool) -> None:
        self.taking, self.share_sum, self.dev_sum, self.dev_steps = 0, 0.0, 0.0, 0
        self.onsets: list[float] = []
        self.was_on = False
        self.fallbacks = 0
        self.trace: dict[str, list] | None = (
            {"t": [], "distance": [], "intervention": [], "pilot_action": [], "applied_action": [],
             "events": []} if trace else None)


class CellController:
    """A cell's pilots and its batched shared-autonomy policy as one controller of the
    lockstep flight loop (:func:`~guardian_policy.pilots.flight.fly_lockstep`): the
    pilots act, then the policy decides every flight's applied control at once.

    Args:
        policy: the cell's policy (:func:`build_policy`), batch ``N`` = the cell's seeds.
        pilots: one simulated pilot per flight, or ``N`` Nones (the guardian flies alone).
        obs_key: the guardian's observation key (its config's ``observation_key``).
        image_key: the env observation entry holding the image.
        dt: the control period (s).
        action_dim: ``m``, the env's action size.
        guardian_weight: the QP's guardian weight, what :func:`guardian_share` reads.

    After each :meth:`act` the step's figures are attributes, ``(N,)`` arrays:
    ``intervention``, ``share`` (the guardian's share of the applied control), ``distance``
    (NaN where the attention is unknown) and ``fallback``; ``t`` is the step's time (s).
    """

    def __init__(self, policy: SharedAutonomyPolicy, pilots: list[Any], obs_key: str, image_key: str,
                 dt: float, action_dim: int, guardian_weight: float) -> None:
        self.policy, self.pilots, self.dt, self.action_dim = policy, pilots, dt, action_dim
        self.guardian_weight = guardian_weight
        self.obs_key, self.image_key = obs_key, image_key
        self.with_pilot = pilots[0] is not None
        self.observe = getattr(policy.gate, "observe", None)  # gates that read the env's info
        self.td: TensorDict | None = None

    def reset(self, seeds: Sequence[int]) -> None:
        """Start ``N`` flights: reset the pilots on ``seeds`` and the policy's carried state."""
        for pilot, seed in zip(self.pilots, seeds, strict=True):
            if pilot is not None:
                pilot.reset(int(seed))
        n = len(seeds)
        self.u_R = np.zeros((n, self.action_dim), np.float32)
        self.gaze = np.zeros((n, 3), np.float32)
        self.td = TensorDict({IS_INIT_KEY: torch.ones(n, 1, dtype=torch.bool)}, [n])
        self.steps = 0
        self.t = 0.0

    def act(self, observations: list[Any], infos: list[dict], active: np.ndarray) -> np.ndarray:
        """The applied controls ``(N, m)`` of one step from the ``N`` observations and infos;
        the pilots of flights not ``active`` ``(N,)`` bool are not asked."""
        if self.steps > 0:
            # the recurrent states and the switch's or gate's state, as TorchRL's step_mdp carries them
            with torch.no_grad():
                self.td = self.policy.carry_over(self.td)
            self.t += self.dt
        self.steps += 1
        for i, pilot in enumerate(self.pilots):
            if not active[i] or pilot is None:
                continue
            self.u_R[i] = np.asarray(pilot.act(observations[i], infos[i]), dtype=np.float32)
            g = pilot.gaze(self.t)
            self.gaze[i] = (g.x, g.y, float(g.valid))
        td = self.td
        td.set(self.obs_key, torch.from_numpy(np.stack([o[self.image_key] for o in observations])).float())
        td.set("state", torch.from_numpy(np.stack([o["state"] for o in observations])).float())
        if self.with_pilot:
            td.set(PILOT_ACTION_KEY, torch.from_numpy(self.u_R.copy()))
            td.set(PILOT_GAZE_KEY, torch.from_numpy(self.gaze.copy()))
        if self.observe is not None:
            self.observe(infos)
        with torch.no_grad():
            self.policy(td)
        # what the cell's figures read of this step, once for the batch
        self.intervention = td.get(INTERVENTION_KEY).numpy().astype(np.float64)
        self.share = guardian_share(self.intervention, self.guardian_weight)
        self.distance = td.get(DISTANCE_KEY).numpy()
        self.fallback = td.get(FALLBACK_KEY).numpy()
        return td.get("action").numpy()


def fly_cell(cfg: ExperimentConfig, cell: Cell, models: Models | None = None,
             on_step: Callable[[dict], None] | None = None) -> tuple[list[dict], dict | None]:
    """Fly every seed of ``cell`` in lockstep; return the episode records and the trace.

    Args:
        cfg: the experiment.
        cell: what to fly.
        models: the loaded networks (default: :func:`load_models` of ``cfg``).
        on_step: called after every step of the ``trace_seed`` flight with that step's
            observation, saliency, centers, gaze, ``I`` and (with a rendering env) the chase
            view: the flight video's feed.

    Returns:
        ``(records, trace)``: one record per seed in seed order; the ``trace_seed`` flight's
        timeline (``t``, ``distance``, ``intervention``, ``pilot_action``, ``applied_action``
        arrays and ``events``) or None.
    """
    models = models or load_models(cfg.guardian, cfg.pilot_model if cell.condition == "attention_gated_saliency"
                                   else None)
    envs = [make_env(cfg, render=on_step is not None and s == cell.trace_seed and cfg.video.chase_view)
            for s in cell.seeds]
    try:
        return _fly(cfg, cell, models, envs, on_step)
    finally:
        for env in envs:
            env.close()


def _fly(cfg, cell, models, envs, on_step):
    spec = experiment_env(cfg.env_id)
    n = len(cell.seeds)
    with_pilot = cell.condition != "guardian_alone"
    pilots = [make_pilot(cell.profile, env) for env in envs] if with_pilot else [None] * n
    policy = build_policy(cfg, cell, models, envs[0])
    dt = float(envs[0].unwrapped.dt)
    ctrl = CellController(policy, pilots, models.guardian.config.observation_key, spec.image_key, dt,
                           int(envs[0].action_space.shape[0]), cfg.gating.guardian_weight)
    eps = [_Episode(trace=seed == cell.trace_seed) for seed in cell.seeds]

    def keep(i: int, tr: Transition) -> None:
        # the figures of the step the controller has just decided
        ep = eps[i]
        inter, share = ctrl.intervention[i], float(ctrl.share[i])
        fallback = bool(ctrl.fallback[i]) and with_pilot
        on = bool(share >= 0.5 - 1e-9)  # the guardian holds the majority (a 0.5 blend ties)
        if on and not ep.was_on:
            ep.onsets.append(ctrl.t)
        ep.was_on = on
        ep.taking += on
        ep.share_sum += share
        ep.fallbacks += fallback
        if with_pilot:
            ep.dev_sum += float(np.abs(tr.action - ctrl.u_R[i]).mean())
            ep.dev_steps += 1
        if ep.trace is not None:
            _trace_step(ep, ctrl.t, ctrl.distance[i], inter,
                        ctrl.u_R[i] if with_pilot else tr.action, tr.action,
                        int(tr.info.get("waypoints_caught", 0)), tr.next_info, fallback)
            if on_step is not None:
                on_step(_video_step(ctrl.td, i, tr.next_observation[spec.image_key], inter, envs[i], ctrl.t, cell))

    flights = fly_lockstep(ctrl, envs, cell.seeds, options=[spec.options_for(int(s)) for s in cell.seeds],
                           on_step=keep)
    records = [_record(cell, flight, ep, dt, spec) for flight, ep in zip(flights, eps, strict=True)]
    trace = next((_finish_trace(ep, flight.seed) for flight, ep in zip(flights, eps, strict=True)
                  if ep.trace is not None), None)
    return records, trace


def _trace_step(ep: _Episode, t: float, dist: float, inter: float, u_R: np.ndarray, u: np.ndarray,
                caught_before: int, info: dict, fallback: bool) -> None:
    tr = ep.trace
    tr["t"].append(t)
    tr["distance"].append(float(dist))
    tr["intervention"].append(float(inter))
    tr["pilot_action"].append(np.asarray(u_R, float).copy())
    tr["applied_action"].append(np.asarray(u, float).copy())
    if int(info.get("waypoints_caught", 0)) > caught_before:
        tr["events"].append({"t": t, "kind": "waypoint"})
    if info.get("crash", False):
        tr["events"].append({"t": t, "kind": "crash"})
    if info.get("success", False):
        tr["events"].append({"t": t, "kind": "success"})
    if fallback:
        tr["events"].append({"t": t, "kind": "fallback"})


def _finish_trace(ep: _Episode, seed: int) -> dict:
    tr = dict(ep.trace)
    for k in ("t", "distance", "intervention", "pilot_action", "applied_action"):
        tr[k] = np.asarray(tr[k], dtype=float)
    tr["seed"] = seed
    return tr


def _video_step(td: TensorDict, i: int, image: np.ndarray, inter: float, env: Any, t: float, cell: Cell) -> dict:
    chase = env.render() if env.unwrapped.render_mode == "rgb_array" else None
    return {
        "observation": image,
        "saliency": td.get(SALIENCY_KEY)[i].numpy(),
        "guardian_center": td.get(CENTER_KEY)[i].numpy(),
        "pilot_gaze": td.get(PILOT_CENTER_KEY)[i].numpy(),
        "intervention": float(inter),
        "chase_rgb": chase,
        "text": f"{cell.condition}  {cell.profile}  seed {cell.seeds[i]}  t={t:5.1f}s",
        "guardian_action": td.get(GUARDIAN_ACTION_KEY)[i].numpy(),
    }


def _record(cell: Cell, flight: Flight, ep: _Episode, dt: float, spec: EnvSpec) -> dict:
    """The flight loop's episode record with the cell's fields before it and the
    experiment's figures after it (:mod:`guardian_policy.experiment.results`)."""
    base = episode_record(flight, spec)
    steps = max(flight.steps, 1)
    return {
        "condition": cell.condition,
        "profile": cell.profile,
        "seed": flight.seed,
        "round": flight.seed - cell.round0_seed,
        "tag": cell.tag,
        "d_f": cell.d_f,
        **base,
        "duration_s": flight.steps * dt,
        "intervention_rate": ep.taking / steps,
        "guardian_share": ep.share_sum / steps,
        "authority_kept": ep.dev_sum / ep.dev_steps if ep.dev_steps else math.nan,
        "pilot_fallback_steps": ep.fallbacks,
        "crash_time_s": flight.steps * dt if base["crash"] else None,
        "intervention_onsets_s": [round(x, 4) for x in ep.onsets],
        **{f"param_{k}": v for k, v in cell.params},
    }
