"""Closed-loop evaluation: a policy (or any pilot) flies the env alone on fixed seeds.

    python -m guardian_policy.training.evaluation canyon_cfc --first-seed 0 --episodes 100
    python -m guardian_policy.training.evaluation expert --first-seed 0 --episodes 100
    python -m guardian_policy.training.evaluation runs/guardian_forest_cfc/checkpoints/step_004000 \\
        --env-id guardian_policy/ForestTarget-v0 --env-kwargs '{}' --first-seed 0 --episodes 12

Which figures a run of seeds gets depends on what the env's info reports
(:data:`guardian_policy.pilots.flight.INFO_FIELDS` puts it into the episode records);
:data:`FIGURES` computes each one whose record keys every episode holds:

=====================  ====================  =============================================
figure                 record keys           reported for
=====================  ====================  =============================================
``reward``             ``reward``            every env: mean episode return, normal 95% CI
``crash_rate``         ``crash``             every env: Wilson 95% CI
``success_rate``       ``success``           ForestTarget (reached the chair): Wilson 95% CI
``waypoint_fraction``  ``caught``, ``total`` CanyonRun: caught / total over all episodes
``max_deviation``      ``max_deviation``     ForestTarget: mean of the paper's max(d) (m), normal CI
``max_speed``          ``max_speed``         ForestTarget: mean of the paper's max(v) (m/s), normal CI
=====================  ====================  =============================================

CanyonRun's reward is +0.5 per waypoint and +0.0001 per step; ForestTarget's +1 per metre
closed toward the chair, +10 on success, -10 on a crash. Any of these figures with a
direction in :data:`guardian_policy.training.config.METRICS` can pick the best checkpoint
(``eval.metric``). The training loop uses validation seeds (see the seeds table of
:mod:`guardian_policy.training.config`); the model card uses the held-out 0..99.

A saved policy flies the env it was validated on (a run's ``eval.env_id`` and
``eval.env_kwargs``) or, shipped, the one of its held-out test (:func:`policy_env`), unless
``--env-id`` / ``--env-kwargs`` name another: a policy trained on another sensor is then not
scored on images it never saw.

Reset options: ``reset_options`` (a list of ``env.reset`` options dicts) gives episode
``i`` the entry ``i % len(reset_options)``, as the recorder's ``env.reset_options`` do:
ForestTarget's validation cycles its 4 start points x 3 seasons.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import yaml
from tqdm import tqdm

from guardian_policy.envs.canyon.spec import CANYON_RUN_ID
from guardian_policy.pilots import NetworkPilot, make_expert
from guardian_policy.pilots.flight import fly as fly_pilot
from guardian_policy.pilots.flight import info_figures
from guardian_policy.policies import GuardianPolicy
from guardian_policy.policies.modeling_guardian import resolve_pretrained
from guardian_policy.training.config import parse_config
from guardian_policy.training.finetune_config import FINETUNE_SECTION, parse_finetune_config
from guardian_policy.utils.env_ids import check_env_id
from guardian_policy.utils.files import write_json
from guardian_policy.utils.machine import kernel_fingerprint
from guardian_policy.utils.stats import wilson_interval


def _mean_ci(name: str, values: Sequence[float], *, with_std: bool = False) -> dict[str, Any]:
    """``name``: mean, ``name_ci95``: normal 95% interval (NaN for one episode)."""
    v = np.asarray(values, dtype=np.float64)
    half = 1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else math.nan
    out = {name: float(v.mean()), f"{name}_ci95": [float(v.mean() - half), float(v.mean() + half)]}
    if with_std:
        out[f"{name}_std"] = float(v.std())
    return out


def _rate(name: str, flags: Sequence[bool]) -> dict[str, Any]:
    """``name``: share of True, ``name_ci95``: Wilson 95% interval."""
    k, n = sum(bool(f) for f in flags), len(flags)
    return {name: k / n, f"{name}_ci95": list(wilson_interval(k, n))}


def _waypoints(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    caught, total = sum(r["caught"] for r in records), sum(r["total"] for r in records)
    return {"waypoint_fraction": caught / max(total, 1)}


#: ``(figure, record keys it reads, records -> {figure: value, ...})``, in output order.
FIGURES: tuple[tuple[str, tuple[str, ...], Callable[[Sequence[Mapping[str, Any]]], dict]], ...] = (
    ("reward", ("reward",), lambda rs: _mean_ci("reward", [r["reward"] for r in rs], with_std=True)),
    ("crash_rate", ("crash",), lambda rs: _rate("crash_rate", [r["crash"] for r in rs])),
    ("success_rate", ("success",), lambda rs: _rate("success_rate", [r["success"] for r in rs])),
    ("waypoint_fraction", ("caught", "total"), _waypoints),
    ("max_deviation", ("max_deviation",), lambda rs: _mean_ci("max_deviation", [r["max_deviation"] for r in rs])),
    ("max_speed", ("max_speed",), lambda rs: _mean_ci("max_speed", [r["max_speed"] for r in rs])),
)


def figure_names(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """The :data:`FIGURES` that ``records`` support (every record holds the keys), in order."""
    return [name for name, keys, _ in FIGURES if records and all(k in r for r in records for k in keys)]


def summarize(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregate per-episode records (:func:`guardian_policy.pilots.flight.fly`'s).

    Returns:
        dict with ``episodes``, ``seeds``, then each figure the records support with its
        interval (``reward``, ``reward_ci95``, ``reward_std``, ``crash_rate``,
        ``crash_rate_ci95``, and e.g. ``waypoint_fraction`` for CanyonRun or
        ``success_rate``, ``success_rate_ci95``, ``max_deviation``, ``max_deviation_ci95``,
        ``max_speed``, ``max_speed_ci95`` for ForestTarget), then ``mean_steps``.
    """
    n = len(records)
    if n == 0:
        raise ValueError("records must hold at least one episode. Got none.")
    missing = sorted({k for k in ("seed", "reward", "crash", "steps") for r in records if k not in r})
    if missing:
        raise ValueError(f"records must each hold seed, reward, crash and steps. Missing {missing}.")
    out: dict[str, Any] = {"episodes": n, "seeds": [r["seed"] for r in records]}
    supported = set(figure_names(records))
    for name, _, compute in FIGURES:
        if name in supported:
            out.update(compute(records))
    out["mean_steps"] = float(np.mean([r["steps"] for r in records]))
    return out


def fly(pilot: Any, env: Any, seed: int, options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One episode of ``pilot`` in ``env`` from ``seed`` (see :func:`guardian_policy.pilots.flight.fly`)."""
    return fly_pilot(pilot, env, seed, options=options)[0]


def make_eval_env(env_id: str, env_kwargs: dict[str, Any] | None = None):
    """``gymnasium.make(env_id, **env_kwargs)`` after registering the package's envs; ``env_id``
    must be registered or import a trusted module (:func:`~guardian_policy.utils.env_ids.check_env_id`)."""
    return gym.make(check_env_id(env_id), **(env_kwargs or {}))


def episode_options(reset_options: Sequence[Mapping[str, Any]] | None, i: int) -> dict[str, Any] | None:
    """Reset options of episode ``i``: ``reset_options[i % len]``, None without a schedule."""
    if not reset_options:
        return None
    return dict(reset_options[i % len(reset_options)])


def reported_figures(env_id: str, env_kwargs: dict[str, Any] | None = None, seed: int = 0,
                     options: Mapping[str, Any] | None = None) -> list[str]:
    """The figures an evaluation on ``env_id`` will report, from one ``reset``'s info
    (what the env declares), without flying."""
    env = make_eval_env(env_id, env_kwargs)
    try:
        _, info = (env.reset(seed=int(seed)) if options is None
                   else env.reset(seed=int(seed), options=dict(options)))
    finally:
        env.close()
    return figure_names([{"seed": seed, "reward": 0.0, "crash": False, "steps": 0, **info_figures(info)}])


def image_key(env: Any, image_shape: Sequence[int] | None, observation_key: str | None = None) -> str | None:
    """The env observation entry the policy reads.

    ``observation_key`` if given (checked against the env's Dict observation), else the one
    entry shaped ``image_shape``; None for a non-Dict observation (the array itself).
    """
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict):
        return observation_key
    if observation_key is not None:
        if observation_key not in space.spaces:
            raise ValueError(f"observation_key must be an entry of the env's observation "
                             f"{sorted(space.spaces)}. Got {observation_key!r}.")
        return observation_key
    shape = tuple(int(s) for s in image_shape or ())
    keys = [k for k, s in space.spaces.items() if tuple(s.shape or ()) == shape]
    if len(keys) != 1:
        raise ValueError(f"observation_key must be given: the env's observation entries "
                         f"{ {k: tuple(s.shape or ()) for k, s in space.spaces.items()} } hold "
                         f"{len(keys)} of the policy's image_shape {shape}.")
    return keys[0]


def evaluate_policy(
    policy: Any,
    seeds: Sequence[int],
    *,
    env_id: str = CANYON_RUN_ID,
    env_kwargs: dict[str, Any] | None = None,
    observation_key: str | None = None,
    reset_options: Sequence[Mapping[str, Any]] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Fly ``policy`` alone on each seed; return :func:`summarize`'s figures and episodes.

    Args:
        policy: a ``GuardianPolicy`` (flown through ``NetworkPilot``, in eval mode and without
            gradients) or any pilot with ``reset`` and ``act(obs, info)``.
        seeds: the env seeds, one episode each.

    Keyword Args:
        env_id, env_kwargs: the env (``gymnasium.make``).
        observation_key: the image entry of the env's Dict observation the policy reads
            (CanyonRun ``"raycast"``, ForestTarget ``"image"``); None: the entry shaped like
            the policy's ``config.image_shape``.
        reset_options: ``env.reset`` options, episode ``i`` taking entry ``i % len``
            (e.g. ForestTarget's start points and seasons); None: none.
        progress: show a tqdm bar.

    Returns:
        dict with :func:`summarize`'s figures (CanyonRun: ``reward``, ``reward_ci95``,
        ``crash_rate``, ``crash_rate_ci95``, ``waypoint_fraction``; ForestTarget: also
        ``success_rate`` and its Wilson interval, ``max_deviation``, ``max_speed``, no
        waypoints), ``mean_steps``, ``wall_s`` and ``per_episode`` (the records).
    """

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must hold at least one seed. Got none.")
    if reset_options is not None and not all(isinstance(o, Mapping) for o in reset_options):
        raise TypeError(f"reset_options must be a list of dicts or None. Got {reset_options!r}.")
    env = make_eval_env(env_id, env_kwargs)
    was_training = False
    try:
        if isinstance(policy, torch.nn.Module):
            config = getattr(policy, "config", None)
            key = image_key(env, getattr(config, "image_shape", None), observation_key)
            was_training = policy.training
            policy.eval()
            dt = 1.0 / float(getattr(config, "fps", 20.0))
            pilot = NetworkPilot(policy, observation_key=key, dt=dt)
        else:
            pilot = policy
        t0 = time.perf_counter()
        records = []
        with torch.no_grad():
            for i, seed in enumerate(tqdm(seeds, desc="eval", unit="ep", disable=not progress, leave=False)):
                records.append(fly(pilot, env, seed, episode_options(reset_options, i)))
    finally:
        env.close()
        if was_training:
            policy.train()
    return {**summarize(records), "wall_s": time.perf_counter() - t0, "per_episode": records}


def format_figures(out: Mapping[str, Any]) -> str:
    """One line of the scalar figures of :func:`summarize` (with their intervals)."""
    parts = []
    for name, _, _ in FIGURES:
        if name in out:
            ci = out.get(f"{name}_ci95")
            parts.append(f"{name} {out[name]:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""))
    return ", ".join(parts)


def policy_env(name_or_path: str) -> dict[str, Any] | None:
    """The env a saved policy was last flown on: ``{"env_id", "env_kwargs", "reset_options"}``.

    A training or fine-tuning run or checkpoint: its recipe's closed-loop validation env
    (``eval.*`` of ``train_config.yaml``, parsed as its command parses it); a shipped policy: the env of its
    held-out test (``training_summary.json``). None if the folder records neither. The
    evaluation CLI flies a policy on it unless told otherwise, so that a policy trained on a
    non-default sensor (``ray_supersample``, ``fov_deg``) is not scored on images it never saw.
    """
    folder = resolve_pretrained(name_or_path)
    recipe, summary = folder / "train_config.yaml", folder / "training_summary.json"
    if recipe.is_file():
        raw = yaml.safe_load(recipe.read_text()) or {}
        parse = parse_finetune_config if FINETUNE_SECTION in raw else parse_config
        ev = parse([str(recipe)]).eval
        env: Mapping[str, Any] | None = {"env_id": ev.env_id, "env_kwargs": ev.env_kwargs,
                                         "reset_options": ev.reset_options}
    elif summary.is_file():
        env = (json.loads(summary.read_text()).get("test_closed_loop") or {}).get("env")
    else:
        env = None
    if not env or "env_id" not in env:
        return None
    return {"env_id": env["env_id"], "env_kwargs": dict(env.get("env_kwargs") or {}),
            "reset_options": env.get("reset_options") or None}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """CLI: evaluate a shipped policy / folder, or ``expert``, on consecutive seeds."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policy", help="shipped name, saved-policy folder, or 'expert'")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (0..99: held-out test)")
    ap.add_argument("--episodes", type=int, default=100, help="number of consecutive seeds")
    ap.add_argument("--env-id", default=None,
                    help="gymnasium id (default: the env the policy was validated or tested on, "
                         "else guardian_policy/CanyonRun-v0)")
    ap.add_argument("--env-kwargs", type=json.loads, default=None,
                    help="JSON keyword arguments of gymnasium.make (default: the policy's own env's, "
                         'else CanyonRun {"mode": "regular"})')
    ap.add_argument("--mode", default=None, help="CanyonRun mode (sets env-kwargs' mode)")
    ap.add_argument("--reset-options", type=json.loads, default=None,
                    help="JSON list of env.reset options, cycled over the episodes")
    ap.add_argument("--expert-kwargs", type=json.loads, default=None,
                    help='with policy "expert": JSON keyword arguments of the expert '
                         '(e.g. {"preferred_clearance": 40.0})')
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.expert_kwargs is not None and args.policy != "expert":
        ap.error(f"--expert-kwargs applies to the policy 'expert' only. Got policy {args.policy!r}.")
    torch.set_num_threads(1)
    own = (policy_env(args.policy) if args.policy != "expert" and args.env_id is None
           and args.env_kwargs is None else None)
    if own is not None:
        args.env_id = own["env_id"]
        args.env_kwargs = own["env_kwargs"]
        if args.reset_options is None:
            args.reset_options = own["reset_options"]
        print(f"env: {args.env_id} {json.dumps(args.env_kwargs)} (the policy's own; "
              "--env-id / --env-kwargs choose another)")
    args.env_id = args.env_id or CANYON_RUN_ID
    env_kwargs = dict(args.env_kwargs if args.env_kwargs is not None
                      else {"mode": "regular"} if args.env_id == CANYON_RUN_ID else {})
    if args.mode is not None:
        env_kwargs["mode"] = args.mode
    if args.policy == "expert":
        env = make_eval_env(args.env_id, env_kwargs)
        policy: Any = make_expert(env, **(args.expert_kwargs or {}))
        env.close()
    else:
        policy = GuardianPolicy.from_pretrained(args.policy, write_saliency=False)
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    out = evaluate_policy(policy, seeds, env_id=args.env_id, env_kwargs=env_kwargs,
                          reset_options=args.reset_options, progress=True)
    out["policy"] = args.policy
    if args.expert_kwargs is not None:
        out["expert_kwargs"] = args.expert_kwargs
    # what was flown, so that the figures can be re-flown (the shipped policies' test does),
    # and where: on another CPU the same seeds repeat the figures in distribution only
    out["env"] = {"env_id": args.env_id, "env_kwargs": env_kwargs, "reset_options": args.reset_options}
    out["machine"] = kernel_fingerprint()
    print(f"{args.policy}: {format_figures(out)} on seeds {seeds.start}..{seeds.stop - 1} "
          f"({out['wall_s']:.0f} s)")
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
