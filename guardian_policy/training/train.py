"""``guardian-policy train RECIPE [--a.b=value ...] [--resume]``: behaviour cloning.

``RECIPE`` is a YAML file of :class:`~guardian_policy.training.config.TrainConfig` fields
(``recipes/guardian_canyon_cfc.yaml``); any field can be overridden on the command line.
``--resume`` continues the run in ``output_dir`` from its last checkpoint and, with the same
seed, reproduces the loss curve an unbroken run would have drawn. The same command runs
under ``accelerate launch [--num_processes N] [--cpu] -m guardian_policy.training.train ...``.

Examples::

    guardian-policy train recipes/guardian_canyon_cfc.yaml
    guardian-policy train recipes/guardian_canyon_cfc.yaml --steps=50 --output_dir=runs/try
    guardian-policy train recipes/guardian_canyon_cfc.yaml --output_dir=runs/try --resume
    python -m guardian_policy.training.train recipes/guardian_canyon_lstm.yaml --eval.every=0
"""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path
from typing import Any

from guardian_policy.training.config import TrainConfig

USAGE = "usage: guardian-policy train RECIPE.yaml [--a.b=value ...] [--resume]  (--help: fields)"


class RecipeError(ValueError):
    """A recipe or override names a field that does not exist or holds a bad value."""


def parse_config(argv: list[str]) -> TrainConfig:
    """TrainConfig from ``[RECIPE, --overrides...]`` (``RECIPE`` may be omitted: defaults).

    A bare ``--resume`` means ``--resume=true``.

    Raises:
        FileNotFoundError: ``RECIPE`` is not a file.
        RecipeError: naming the unknown or invalid field (and the recipe).
    """
    import draccus
    from draccus.utils import DecodingError, ParsingError

    recipe = None
    if argv and not argv[0].startswith("-"):
        recipe, argv = argv[0], argv[1:]
        if not Path(recipe).is_file():
            raise FileNotFoundError(f"RECIPE must be a YAML file. Got {recipe!r} (no such file).")
    argv = ["--resume=true" if a == "--resume" else a for a in argv]
    where = f"recipe {recipe}" if recipe else "the config"
    try:
        return draccus.parse(config_class=TrainConfig, config_path=recipe, args=argv)
    except (DecodingError, ParsingError) as err:
        # a field's own check (__post_init__) says what is wrong better than draccus does
        cause = err.__cause__
        why = f"{err}; {cause}" if isinstance(cause, ValueError | TypeError) else str(err)
        raise RecipeError(f"{where} has an invalid field: {why}") from err
    except SystemExit as err:  # argparse rejected an override (the message is on stderr)
        if err.code in (0, None):  # --help
            raise
        bad = [a for a in argv if a.startswith("--")]
        raise RecipeError(
            f"the overrides {bad} must name TrainConfig fields (--a.b=value); see --help."
        ) from err


def run(argv: list[str], command: str | None = None) -> dict[str, Any]:
    """Parse ``argv`` and train; return the final metrics."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from guardian_policy.training.loop import train

    cfg = parse_config(argv)
    return train(cfg, command=command or "guardian-policy train " + shlex.join(argv))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``guardian-policy train``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        print(USAGE, file=sys.stderr)
        return 2
    try:
        run(argv)
    except (RecipeError, FileNotFoundError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: resume with the same command and --resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
