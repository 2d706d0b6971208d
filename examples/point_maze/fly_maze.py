"""Fly pilots or saved guardians alone on PointMazeCamera and table their outcomes.

Pilots are built by ``guardian_policy.pilots.make_pilot`` (the planning expert, the
literature's noisy and laggy pilots around it, the package's simulated human profiles);
guardians are folders loaded with ``GuardianPolicy.from_pretrained`` and flown by
``NetworkPilot`` on the image and the ball's state. Every pilot flies the same seeds (the
same goals and starts). Seeds in the EnvSpec's validation range (21000..21199) must lie
in it; other seeds must meet no reserved range.

Run from the repository root::

    .venv/bin/python examples/point_maze/fly_maze.py                          # the README's pilots table
    .venv/bin/python examples/point_maze/fly_maze.py --episodes=20 --pilots expert peer_noisy
    .venv/bin/python examples/point_maze/fly_maze.py --guardians examples/point_maze/guardian_maze_cfc

The table (markdown) goes to stdout, progress to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the env's module, beside this script

import point_maze_camera  # noqa: E402 (registers the env, its EnvSpec and the peers' pilots)

from guardian_policy.experiment import wilson_interval  # noqa: E402
from guardian_policy.pilots import PEER_PILOTS, NetworkPilot, fly, load_profiles, make_pilot  # noqa: E402
from guardian_policy.policies import GuardianPolicy  # noqa: E402

SPEC = point_maze_camera.SPEC
OUTCOMES = point_maze_camera.OUTCOMES
SCRIPTED = ("expert", *PEER_PILOTS)
_VALIDATION = next(range(a, b + 1) for a, b, use in SPEC.reserved_seeds if use == "validation")


def pilot_names() -> list[str]:
    """The scripted pilots, then the package's shipped simulated human profiles."""
    return [*SCRIPTED, *load_profiles()]


def check_seeds(seeds: range) -> None:
    """Seeds starting in the validation range must lie in it; others meet no reserved range.

    Raises:
        ValueError: naming the seeds and the range.
    """
    if _VALIDATION.start <= seeds.start < _VALIDATION.stop:
        if seeds.stop > _VALIDATION.stop:
            raise ValueError(f"validation seeds must lie in {_VALIDATION.start}..{_VALIDATION.stop - 1}. "
                             f"Got {seeds.start}..{seeds.stop - 1}.")
        return
    SPEC.check_seeds(seeds, "evaluation")


def load_guardian(folder: str | Path) -> NetworkPilot:
    """The guardian saved in ``folder``, in eval mode, as a pilot on the env's image."""
    policy = GuardianPolicy.from_pretrained(str(folder), write_saliency=False)
    policy.eval()
    return NetworkPilot(policy, observation_key=SPEC.image_key, dt=1.0 / policy.config.fps)


def fly_pilot(pilot: Any, seeds: range, env: gym.Env) -> list[dict[str, Any]]:
    """``pilot`` alone once on each seed: ``guardian_policy.pilots.fly``'s records, each with
    its ``outcome`` (one of :data:`OUTCOMES`).

    Raises:
        RuntimeError: an episode that ended without exactly one outcome.
    """
    records = []
    with torch.no_grad():
        for seed in seeds:
            record, _ = fly(pilot, env, seed)
            timeout = not record["crash"] and not record["success"]
            flags = {"success": record["success"], "crash": record["crash"], "timeout": timeout}
            if sum(map(bool, flags.values())) != 1:
                raise RuntimeError(f"seed {seed}: the episode ended with outcomes {flags}; expected one.")
            records.append({**record, "outcome": next(k for k, v in flags.items() if v)})
    return records


def summarize(name: str, records: list[dict[str, Any]], dt: float) -> dict[str, Any]:
    """Outcome rates with Wilson 95 % intervals and the mean time to the goal (successes)."""
    n = len(records)
    row: dict[str, Any] = {"pilot": name, "episodes": n}
    for k in OUTCOMES:
        hits = sum(r["outcome"] == k for r in records)
        row[k] = (hits / n, *wilson_interval(hits, n))
    times = [r["steps"] * dt for r in records if r["outcome"] == "success"]
    row["time_to_goal_s"] = float(np.mean(times)) if times else float("nan")
    return row


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table."""
    def pct(cell: tuple[float, float, float]) -> str:
        p, lo, hi = cell
        return f"{100 * p:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"

    lines = ["| pilot | episodes | success % [95 % CI] | wall crash % [95 % CI] | timeout % [95 % CI] "
             "| time to goal (s) |", "|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['pilot']} | {row['episodes']} | {pct(row['success'])} | {pct(row['crash'])} "
                     f"| {pct(row['timeout'])} | {row['time_to_goal_s']:.2f} |")
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pilots", nargs="+", default=None,
                        help="pilots to fly (default: every scripted pilot and shipped profile; none with --guardians)")
    parser.add_argument("--guardians", nargs="+", default=[], help="saved guardian folders to fly alone")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed (default 0: held-out evaluation)")
    parser.add_argument("--episodes", type=int, default=100, help="consecutive seeds (default 100)")
    parser.add_argument("--json", default=None, help="also write the rows and episodes to this JSON file")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be positive. Got {args.episodes}.")
    unknown = sorted(set(args.pilots or ()) - set(pilot_names()))
    if unknown:
        parser.error(f"--pilots must be among {pilot_names()}. Got {unknown}.")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    check_seeds(seeds)
    env = gym.make(point_maze_camera.ENV_ID)
    dt = float(env.unwrapped.dt)
    names = args.pilots if args.pilots is not None else ([] if args.guardians else pilot_names())
    flyers: list[tuple[str, Any]] = [(n, make_pilot(n, env)) for n in names]
    flyers += [(Path(g).name, load_guardian(g)) for g in args.guardians]
    rows, out = [], []
    for name, pilot in flyers:
        t0 = time.perf_counter()
        records = fly_pilot(pilot, seeds, env)
        row = summarize(name, records, dt)
        rows.append(row)
        out.append({**row, "seeds": [seeds.start, seeds.stop - 1], "per_episode": records})
        if not args.quiet:
            print(f"{name}: " + " ".join(f"{k} {row[k][0]:.2f}" for k in OUTCOMES)
                  + f" ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    env.close()
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
