"""Export a training run's best checkpoint as a shipped policy.

    python -m guardian_policy.training.export runs/canyon_cfc canyon_cfc

writes ``guardian_policy/pretrained/<name>/`` (``--destination DIR``: ``DIR/<name>/``) with
``config.json`` and ``model.safetensors``
(``GuardianPolicy.from_pretrained(name)`` loads them) and ``training_summary.json``: the
command, the dataset fingerprint, steps, wall time on this machine and the closed-loop
metrics of the exported checkpoint. The checkpoint must load first (typed config, weights
that match their ``weights_sha256`` and are finite): damaged weights are never shipped.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

from guardian_policy.policies.modeling_guardian import (
    CONFIG_NAME,
    PRETRAINED_DIR,
    WEIGHTS_NAME,
    read_config,
    read_weights,
)
from guardian_policy.training import checkpoint as ckpt
from guardian_policy.utils.files import read_json, read_json_lines
from guardian_policy.utils.machine import kernel_fingerprint

SUMMARY_NAME = "training_summary.json"
MAX_WEIGHTS_BYTES = 5 * 1024 * 1024


def export_pretrained(
    run_dir: str | Path,
    name: str,
    *,
    which: str = "best",
    destination: str | Path | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Copy a run's checkpoint into ``guardian_policy/pretrained/<name>/`` with its summary.

    Args:
        run_dir: a finished (or stopped) training run folder.
        name: the shipped name (letters, digits, ``_``, ``-``).

    Keyword Args:
        which: ``"best"`` (by the closed-loop metric) or ``"last"``.
        destination: parent folder instead of the package's ``pretrained/``.
        extra: more entries for ``training_summary.json`` (e.g. held-out test figures).

    Returns:
        the exported folder.
    """
    run_dir = Path(run_dir)
    if not re.fullmatch(r"[A-Za-z0-9_\-]+", str(name)):
        raise ValueError(f"name must be letters, digits, '_' or '-'. Got {name!r}.")
    if which not in ("best", "last"):
        raise ValueError(f"which must be 'best' or 'last'. Got {which!r}.")
    pointer = ckpt.read_pointer(run_dir, which) or ckpt.read_pointer(run_dir, "last")
    if pointer is None:
        raise FileNotFoundError(f"run_dir must hold a training run with checkpoints. Got {run_dir}.")
    src = Path(pointer["path"])
    size = (src / WEIGHTS_NAME).stat().st_size
    if size > MAX_WEIGHTS_BYTES:
        raise ValueError(f"{src / WEIGHTS_NAME} is {size / 1e6:.1f} MB; shipped weights must be < 5 MB.")

    # the checkpoint must load as a policy before it ships (config types, checksum, finite weights)
    read_weights(src, expected_sha256=read_config(src)[1])

    def read(p: str) -> Any:
        f = run_dir / p
        return read_json(f) if f.is_file() else None

    final, info = read("final_metrics.json") or {}, read("run_info.json") or {}
    fingerprint = read("dataset_fingerprint.json") or {}
    evals = [e for e in read_json_lines(run_dir / "metrics.jsonl") if e.get("kind") == "eval"]
    step = int(pointer["step"]) if "step" in pointer else int(src.name.split("_")[-1])
    chosen = next((e for e in evals if e.get("step") == step), None)
    summary = {
        "name": name,
        "commands": info.get("commands", []),
        "checkpoint": f"{which} ({src.name})",
        "checkpoint_step": step,
        "steps": final.get("steps"),
        "wall_s": final.get("wall_s"),
        "samples_per_s": final.get("samples_per_s"),
        "machine": {"cpus": os.cpu_count(), "world_size": info.get("world_size"),
                    "device": info.get("device"), "torch": info.get("torch"), **kernel_fingerprint()},
        "dataset": {"root": fingerprint.get("root"), "fingerprint": fingerprint.get("fingerprint"),
                    "info_sha256": fingerprint.get("info_sha256")},
        "validation_closed_loop": chosen,
        # final_train_mse or final_train_cross_entropy, as the action head trained
        **{k: v for k, v in final.items() if k.startswith("final_train_")},
        **(extra or {}),
    }
    dest = Path(destination) if destination is not None else PRETRAINED_DIR
    out = dest / name
    tmp = dest / (name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in (CONFIG_NAME, WEIGHTS_NAME):
        shutil.copyfile(src / f, tmp / f)
        os.chmod(tmp / f, 0o644)  # safetensors writes 0600; shipped files are world-readable
    (tmp / SUMMARY_NAME).write_text(json.dumps(summary, indent=2) + "\n")
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    return out


ROUND_FIGURES = ("episodes", "success_rate", "crash_rate", "reward", "waypoint_fraction",
                 "max_deviation", "max_speed")
"""The held-out figures kept of each earlier round (``training_summary.json``'s ``rounds``)."""


def round_figures(evaluation: dict[str, Any], source: str | Path = "evaluation") -> dict[str, Any]:
    """The figures of one round's held-out evaluation (the evaluation CLI's ``--json``): its
    ``policy`` and the :data:`ROUND_FIGURES` it holds.

    Raises:
        ValueError: ``evaluation`` names no policy or holds no episodes (``source`` is named).
    """
    if not isinstance(evaluation, dict) or not evaluation.get("policy") or not evaluation.get("episodes"):
        raise ValueError(f"{source}: a round's evaluation must name its policy and hold episodes "
                         "(the --json of python -m guardian_policy.training.evaluation).")
    return {"policy": str(evaluation["policy"]),
            **{k: evaluation[k] for k in ROUND_FIGURES if k in evaluation}}


def main(argv: list[str] | None = None) -> Path:
    """CLI: ``python -m guardian_policy.training.export RUN_DIR NAME [--which last] [--test-json F]
    [--rounds-json F ...] [--destination DIR]``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("name")
    ap.add_argument("--which", default="best", choices=["best", "last"])
    ap.add_argument("--test-json", default=None,
                    help="held-out evaluation to store as test_closed_loop (the --json of "
                         "python -m guardian_policy.training.evaluation)")
    ap.add_argument("--rounds-json", nargs="+", default=None, metavar="F",
                    help="held-out evaluations of the earlier training rounds, in order (the --json "
                         "of python -m guardian_policy.training.evaluation), stored as rounds: the "
                         "model card's table of rounds ends with --test-json's")
    ap.add_argument("--destination", default=None, metavar="DIR",
                    help="parent folder of the exported policy (default: the package's pretrained/; "
                         "a user's env ships its policies beside its own code)")
    args = ap.parse_args(argv)
    extra: dict[str, Any] = {}
    if args.test_json:
        extra["test_closed_loop"] = read_json(args.test_json)
    if args.rounds_json:
        if not args.test_json:
            ap.error("--rounds-json needs --test-json: the table of rounds ends with the exported one")
        extra["rounds"] = [round_figures(read_json(f), f) for f in args.rounds_json]
    out = export_pretrained(args.run_dir, args.name, which=args.which, extra=extra or None,
                            destination=args.destination)
    print(out)
    return out


if __name__ == "__main__":
    main()
