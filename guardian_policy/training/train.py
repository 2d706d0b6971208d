"""``guardian-policy train RECIPE [--a.b=value ...] [--resume]``: behaviour cloning.

``RECIPE`` is a YAML file of :class:`~guardian_policy.training.config.TrainConfig` fields
(``recipes/guardian_forest_cfc.yaml``); any field can be overridden on the command line.
``--resume`` continues the run in ``output_dir`` from its last checkpoint and, with the same
seed, reproduces the loss curve an unbroken run would have drawn. The same command runs
under ``accelerate launch [--num_processes N] [--cpu] -m guardian_policy.training.train ...``.

Examples::

    guardian-policy train recipes/guardian_forest_cfc.yaml
    guardian-policy train recipes/guardian_forest_cfc.yaml --steps=50 --output_dir=runs/try
    guardian-policy train recipes/guardian_forest_cfc.yaml --output_dir=runs/try --resume
    python -m guardian_policy.training.train recipes/pilot_imitation_canyon.yaml --eval.every=0

The guardians' rounds (behaviour cloning, then DAgger) run as one command,
``guardian-policy dagger recipes/dagger_canyon.yaml`` (or ``dagger_forest.yaml``;
:mod:`guardian_policy.training.dagger`).
"""

from __future__ import annotations

import shlex
import sys
from typing import Any

from guardian_policy.training.config import parse_config
from guardian_policy.training.loop import train
from guardian_policy.utils.recipes import RecipeError, run_recipe_command

__all__ = ["RecipeError", "main", "parse_config", "run"]

USAGE = "usage: guardian-policy train RECIPE.yaml [--a.b=value ...] [--resume]  (--help: fields)"


def run(argv: list[str], command: str | None = None) -> dict[str, Any]:
    """Parse ``argv`` and train; return the final metrics."""
    cfg = parse_config(argv)
    return train(cfg, command=command or "guardian-policy train " + shlex.join(argv))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``guardian-policy train``; returns the exit status."""
    def train(args: list[str], command: str) -> int:
        run(args)
        return 0

    return run_recipe_command("train", argv, USAGE, train, "interrupted: resume with the same command and --resume")


if __name__ == "__main__":
    sys.exit(main())
