"""YAML recipes with command-line overrides: the one parser every ``guardian-policy`` command uses."""

from __future__ import annotations

import os
import shlex
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import draccus
import yaml
from draccus.utils import DecodingError, ParsingError

T = TypeVar("T")


class RecipeError(ValueError):
    """A recipe or override names a field that does not exist or holds a bad value."""


def run_recipe_command(name: str, argv: list[str] | None, usage: str, run: Callable[[list[str], str], int],
                       interrupted: str) -> int:
    """The ``main`` of a ``guardian-policy NAME RECIPE [--a.b=value ...]`` command.

    ``run(argv, command)`` does the work and returns the exit status; ``command`` is the
    command line as a user would type it (for the outputs' provenance). A missing recipe
    prints ``usage`` (status 2); a bad recipe, override or folder prints ``error: ...``
    without a traceback (status 2); Ctrl-C prints ``interrupted`` (status 130).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        print(usage, file=sys.stderr)
        return 2
    try:
        return run(argv, shlex.join(["guardian-policy", name, *argv]))
    except (RecipeError, FileNotFoundError, FileExistsError, ValueError) as err:
        # a recipe, an override or an output folder is wrong: say which, no traceback
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(interrupted, file=sys.stderr)
        return 130


def parse_recipe(config_class: type[T], argv: list[str], *, flags: tuple[str, ...] = ()) -> T:
    """``config_class`` from ``[RECIPE, --a.b=value ...]`` (``RECIPE`` may be omitted: defaults).

    A bare ``--NAME`` for a name in ``flags`` means ``--NAME=true``. An override whose value
    is a mapping replaces the recipe's mapping whole (``--pilot.kwargs={}`` empties it;
    draccus alone would merge the two, so a key could not be taken out).

    Raises:
        FileNotFoundError: ``RECIPE`` is not a file.
        RecipeError: naming the unknown or invalid field (and the recipe).
    """
    recipe = None
    if argv and not argv[0].startswith("-"):
        recipe, argv = argv[0], argv[1:]
        if not Path(recipe).is_file():
            raise FileNotFoundError(f"RECIPE must be a YAML file. Got {recipe!r} (no such file).")
    argv = [f"{a}=true" if a in {f"--{f}" for f in flags} else a for a in argv]
    where = f"recipe {recipe}" if recipe else "the config"
    trimmed = _without_overridden_mappings(recipe, argv) if recipe else None
    path = recipe
    if trimmed is not None:
        fd, path = tempfile.mkstemp(suffix=".yaml", prefix="recipe-")
        with os.fdopen(fd, "w") as f:
            yaml.safe_dump(trimmed, f, sort_keys=False)
    try:
        return draccus.parse(config_class=config_class, config_path=path, args=argv)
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
            f"the overrides {bad} must name {config_class.__name__} fields (--a.b=value); see --help."
        ) from err
    finally:
        if trimmed is not None:
            os.unlink(path)


def _without_overridden_mappings(recipe: str, argv: list[str]) -> dict[str, Any] | None:
    """The recipe's YAML less each mapping an override gives whole; None when there is none."""
    data = yaml.safe_load(Path(recipe).read_text())
    if not isinstance(data, dict):
        return None
    dropped = False
    for arg in argv:
        key, eq, value = arg.removeprefix("--").partition("=")
        if not (arg.startswith("--") and eq):
            continue
        try:
            given = yaml.safe_load(value)
        except yaml.YAMLError:
            continue
        *parents, last = key.split(".")
        node: Any = data
        for name in parents:
            node = node.get(name) if isinstance(node, dict) else None
        if isinstance(given, dict) and isinstance(node, dict) and isinstance(node.get(last), dict):
            del node[last]
            dropped = True
    return data if dropped else None
