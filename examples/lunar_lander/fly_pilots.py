"""Fly each pilot alone on LunarLanderPad and table its outcomes beside the peers' figures.

Pilots: the pad-aware expert, the literature's noisy (eps 0.3) and laggy (p_repeat 0.85)
pilots around it, and the package's simulated human profiles, all built by
``guardian_policy.pilots.make_pilot``. Seeds: round ``r`` of ``--rounds`` flies seeds
``100 r .. 100 r + episodes - 1`` (the default: 0..299, 3 rounds of 100, as Yoneda et al.
report 3 x 100 episodes), so a quick ``--episodes=10`` run flies a subset of the full one.

Run from the repository root::

    .venv/bin/python examples/lunar_lander/fly_pilots.py                 # the README's table
    .venv/bin/python examples/lunar_lander/fly_pilots.py --episodes=10   # a quick look
    .venv/bin/python examples/lunar_lander/fly_pilots.py --pilots expert noisy --profile-rounds=1

The table (markdown) goes to stdout, progress to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the env's module, beside this script

import lunar_lander_pad  # noqa: E402 (registers the env and its EnvSpec)

from guardian_policy.experiment import wilson_interval  # noqa: E402
from guardian_policy.pilots import PEER_PILOTS, load_profiles, make_pilot, reset_pilot  # noqa: E402

OUTCOMES = lunar_lander_pad.OUTCOMES
SCRIPTED = ("expert", "noisy", "laggy")
#: the peers' pilots, as Yoneda et al. (2023) define them (guardian_policy.pilots.PEER_PILOTS):
#: make_pilot keyword arguments of the package's noisy and laggy pilots
PILOT_KWARGS: dict[str, dict[str, float]] = {base: kw for base, kw in PEER_PILOTS.values()}
#: Yoneda et al. (2023), pilots alone, % over 3 x 100 episodes: (success, crash); their
#: expert is a SAC policy with the pad's position, ours a scripted controller
PEERS: dict[str, tuple[float, float]] = {"expert": (77.7, 12.3), "noisy": (20.7, 28.3), "laggy": (21.3, 76.7)}
ROUND_STRIDE = 100


def profile_names() -> list[str]:
    """The package's shipped simulated human profiles, in the file's order."""
    return list(load_profiles())


def fly_episode(env: gym.Env, pilot: Any, seed: int) -> dict[str, Any]:
    """One flight of ``pilot`` from reset seed ``seed``: ``{"seed", "outcome", "steps",
    "reward", "crash_cause"}``.

    Raises:
        RuntimeError: the env ended the episode without exactly one outcome.
    """
    obs, info = env.reset(seed=seed)
    reset_pilot(pilot, seed)
    done, steps, total = False, 0, 0.0
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.asarray(pilot.act(obs, info), np.float32))
        done, steps, total = terminated or truncated, steps + 1, total + float(reward)
    outcome = [k for k in OUTCOMES if info[k]]
    if len(outcome) != 1:
        raise RuntimeError(f"seed {seed}: the episode ended with outcomes {outcome}; expected exactly one.")
    return {"seed": seed, "outcome": outcome[0], "steps": steps, "reward": total,
            "crash_cause": info["crash_cause"]}


def fly_pilot(name: str, episodes: int, rounds: int, *, progress: bool = True) -> list[dict[str, Any]]:
    """Fly pilot ``name`` alone on ``rounds x episodes`` seeds (see the module docstring)."""
    env = gym.make(lunar_lander_pad.ENV_ID)
    pilot = make_pilot(name, env, **PILOT_KWARGS.get(name, {}))
    records = []
    for r in range(rounds):
        seeds = range(ROUND_STRIDE * r, ROUND_STRIDE * r + episodes)
        lunar_lander_pad.SPEC.check_seeds(seeds, "pilots-alone")
        t0 = time.perf_counter()
        batch = [fly_episode(env, pilot, s) for s in seeds]
        records += batch
        if progress:
            counts = {k: sum(b["outcome"] == k for b in batch) for k in OUTCOMES}
            print(f"{name:>18} round {r + 1}/{rounds} seeds {seeds.start}..{seeds.stop - 1}: "
                  + " ".join(f"{k} {v}" for k, v in counts.items())
                  + f"  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
    env.close()
    return records


def summarize(name: str, records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-outcome counts, rates, Wilson 95 % intervals and the mean episode length."""
    n = len(records)
    row: dict[str, Any] = {"pilot": name, "episodes": n,
                           "mean_steps": float(np.mean([r["steps"] for r in records]))}
    for k in OUTCOMES:
        hits = sum(r["outcome"] == k for r in records)
        row[k] = (hits / n, *wilson_interval(hits, n))
    return row


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table, the peers' figures beside ours."""
    def pct(cell: tuple[float, float, float]) -> str:
        p, lo, hi = cell
        return f"{100 * p:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"

    lines = ["| pilot | episodes | success % [95 % CI] | crash % [95 % CI] | floating % [95 % CI] "
             "| mean steps | peers' success / crash % |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        peers = PEERS.get(row["pilot"])
        peer = f"{peers[0]:.1f} / {peers[1]:.1f}" if peers else "-"
        lines.append(f"| {row['pilot']} | {row['episodes']} | {pct(row['success'])} | {pct(row['crash'])} "
                     f"| {pct(row['floating'])} | {row['mean_steps']:.0f} | {peer} |")
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=100, help="episodes a round (1..100; default 100)")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of the scripted pilots (default 3)")
    parser.add_argument("--profile-rounds", type=int, default=None,
                        help="rounds of the simulated human profiles (default: --rounds)")
    parser.add_argument("--pilots", nargs="+", default=None,
                        help="pilots to fly (default: expert noisy laggy and every shipped profile)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    if not 1 <= args.episodes <= ROUND_STRIDE:
        parser.error(f"--episodes must be in 1..{ROUND_STRIDE}. Got {args.episodes}.")
    if args.rounds < 1 or (args.profile_rounds is not None and args.profile_rounds < 1):
        parser.error(f"--rounds and --profile-rounds must be positive. Got {args.rounds}, {args.profile_rounds}.")
    known = [*SCRIPTED, *profile_names()]
    unknown = sorted(set(args.pilots or ()) - set(known))
    if unknown:
        parser.error(f"--pilots must be among {known}. Got {unknown}.")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    pilots = args.pilots or [*SCRIPTED, *profile_names()]
    profile_rounds = args.profile_rounds or args.rounds
    rows, t0 = [], time.perf_counter()
    for name in pilots:
        rounds = args.rounds if name in SCRIPTED else profile_rounds
        rows.append(summarize(name, fly_pilot(name, args.episodes, rounds, progress=not args.quiet)))
    print(table(rows))
    if not args.quiet:
        print(f"flown in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
