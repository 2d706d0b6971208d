"""Fly a trained Lunar Lander guardian alone and table its outcomes beside the expert's.

The guardian is loaded with ``GuardianPolicy.from_pretrained`` (a shipped folder such as
``examples/lunar_lander/guardian_lander_cfc``, a training run's checkpoint
``runs/.../checkpoints/step_XXXXXX``) and flown by ``guardian_policy.pilots.NetworkPilot``
on the image and the lander's state, one network call a step (50 Hz). Outcomes, Wilson
intervals and the table are :mod:`fly_pilots`'s. ``--checkpoints RUN`` flies every
checkpoint of a training run. Seeds starting in the EnvSpec's validation range
(21000..21199) must lie in it; any other seeds must meet no reserved range.

Run from the repository root::

    .venv/bin/python examples/lunar_lander/fly_guardian.py examples/lunar_lander/guardian_lander_cfc
    .venv/bin/python examples/lunar_lander/fly_guardian.py --first-seed=21000 --episodes=20 \\
        runs/guardian_lander_cfc/checkpoints/step_001000 runs/guardian_lander_cfc/checkpoints/step_002500
    .venv/bin/python examples/lunar_lander/fly_guardian.py --checkpoints runs/guardian_lander_cfc \\
        --first-seed=21000 --episodes=20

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
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the env's module, beside this script

import lunar_lander_pad  # noqa: E402 (registers the env and its EnvSpec)
from fly_pilots import fly_episode, summarize, table  # noqa: E402

from guardian_policy.pilots import NetworkPilot  # noqa: E402
from guardian_policy.policies import GuardianPolicy  # noqa: E402


def load_pilot(folder: str | Path) -> NetworkPilot:
    """The guardian saved in ``folder``, in eval mode, as a pilot on the env's image."""
    policy = GuardianPolicy.from_pretrained(str(folder), write_saliency=False)
    policy.eval()
    return NetworkPilot(policy, observation_key=lunar_lander_pad.SPEC.image_key, dt=1.0 / policy.config.fps)


_VALIDATION = next(range(a, b + 1) for a, b, use in lunar_lander_pad.SPEC.reserved_seeds if use == "validation")


def check_seeds(seeds: range, purpose: str) -> None:
    """Validation seeds must lie in the EnvSpec's ``validation`` range; evaluation seeds must
    meet no reserved range.

    Raises:
        ValueError: naming the seeds and the range.
    """
    if purpose != "validation":
        lunar_lander_pad.SPEC.check_seeds(seeds, purpose)
        return
    if not (_VALIDATION.start <= seeds.start and seeds.stop <= _VALIDATION.stop):
        raise ValueError(f"validation seeds must lie in {_VALIDATION.start}..{_VALIDATION.stop - 1}. "
                         f"Got {seeds.start}..{seeds.stop - 1}.")


def fly_guardian(folder: str | Path, seeds: range, *, purpose: str = "evaluation") -> list[dict[str, Any]]:
    """Fly the guardian in ``folder`` alone once on each seed; :func:`fly_pilots.fly_episode`'s records."""
    check_seeds(seeds, purpose)
    env = gym.make(lunar_lander_pad.ENV_ID)
    pilot = load_pilot(folder)
    with torch.no_grad():
        records = [fly_episode(env, pilot, s) for s in seeds]
    env.close()
    return records


def checkpoints(run_dir: str | Path) -> list[Path]:
    """A training run's checkpoint folders, oldest first."""
    found = sorted(p for p in (Path(run_dir) / "checkpoints").glob("step_*") if p.is_dir()
                   and not p.name.endswith(".tmp"))
    if not found:
        raise ValueError(f"run_dir must hold checkpoints/step_*. Got none in {run_dir}.")
    return found


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="*", default=[],
                        help="saved guardians (config.json + model.safetensors), one row each")
    parser.add_argument("--checkpoints", default=None, help="fly every checkpoint of this training run")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed (default 0: held-out evaluation)")
    parser.add_argument("--episodes", type=int, default=100, help="consecutive seeds (default 100)")
    parser.add_argument("--json", default=None, help="also write the rows (and episodes) to this JSON file")
    args = parser.parse_args(argv)
    if bool(args.folders) == (args.checkpoints is not None):
        parser.error("give either folders or --checkpoints RUN. Got "
                     f"folders={args.folders!r}, --checkpoints={args.checkpoints!r}.")
    if args.episodes < 1:
        parser.error(f"--episodes must be positive. Got {args.episodes}.")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    folders = checkpoints(args.checkpoints) if args.checkpoints else [Path(f) for f in args.folders]
    validation = _VALIDATION.start <= seeds.start < _VALIDATION.stop
    purpose = "validation" if validation else "evaluation"
    rows, out = [], []
    for folder in folders:
        t0 = time.perf_counter()
        records = fly_guardian(folder, seeds, purpose=purpose)
        row = summarize(folder.name if len(folders) > 1 else "guardian", records)
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        out.append({**row, "folder": str(folder), "seeds": [seeds.start, seeds.stop - 1], "per_episode": records})
        print(f"{folder}: success {row['success'][0]:.2f} crash {row['crash'][0]:.2f} "
              f"floating {row['floating'][0]:.2f} ({row['wall_s']:.0f} s)", file=sys.stderr, flush=True)
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
