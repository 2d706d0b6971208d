"""``guardian-policy record RECIPE [--a.b=value ...]``: record a pilot's flights into a
local LeRobot v3.0 dataset.

``RECIPE`` is a YAML file of :class:`~guardian_policy.recording.config.RecordConfig` fields
(``recipes/record_canyon_expert.yaml``); every field can be overridden on the command
line, e.g. ``--episodes=3 --dataset.root=data_local/try --env.kwargs='{mode: narrow}'``
(a dict override is merged into the recipe's dict).
Nothing is fetched from the hub (``HF_HUB_OFFLINE=1``).

Every episode is on disk when it completes. Run again on the same ``dataset.root``, a
recording that was interrupted or killed is repaired to its last completed episode and
resumed (the message says what was kept and dropped); ``--dataset.overwrite=true``
replaces the folder instead, once the rest of the config has been checked.

Examples::

    guardian-policy record recipes/record_canyon_expert.yaml --workers=2
    guardian-policy record recipes/record_canyon_expert.yaml --episodes=3 \\
        --dataset.root=data_local/three --augment.enabled=true
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from tqdm import tqdm

from guardian_policy.data.card import write_dataset_card
from guardian_policy.recording.config import (  # noqa: F401  (re-exported: the config lives here)
    DatasetConfig,
    EnvConfig,
    PilotConfig,
    RecordConfig,
)
from guardian_policy.recording.parallel import record_parallel
from guardian_policy.recording.recorder import RecordSummary, record_to, resume_plan
from guardian_policy.utils.recipes import parse_recipe, run_recipe_command

USAGE = "usage: guardian-policy record RECIPE.yaml [--a.b=value ...]  (--help for the fields)"


def parse_config(argv: list[str]) -> RecordConfig:
    """RecordConfig from ``[RECIPE, --overrides...]`` (``RECIPE`` may be omitted: defaults)."""
    return parse_recipe(RecordConfig, argv)


def run(cfg: RecordConfig, command: str | None = None) -> RecordSummary:
    """Record ``cfg.episodes`` episodes (seeds ``cfg.seed + i``) into ``cfg.dataset.root``,
    then write its dataset card (``README.md``, :mod:`~guardian_policy.data.card`) naming
    ``command`` as what recorded it (None: the stored config)."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    # Hugging Face datasets loads only with a dataset
    import datasets

    datasets.disable_progress_bars()
    root = Path(cfg.dataset.root)
    seeds = [cfg.seed + i for i in range(cfg.episodes)]
    bar = tqdm(
        total=cfg.episodes,
        unit="ep",
        desc=f"record {cfg.pilot.name}",
        disable=not cfg.progress,
        file=sys.stderr,
    )
    try:
        if cfg.workers > 1:
            summary = record_parallel(cfg, root, seeds, bar, overwrite=cfg.dataset.overwrite)
        else:
            if root.exists() and not cfg.dataset.overwrite:
                # a resumed recording's bar starts at the episodes already there, as the
                # parallel recorder's does; record_to raises a refused resume itself
                try:
                    bar.update(len(resume_plan(cfg, root, seeds)[1]))
                except FileExistsError:
                    pass
            state = {"frames": 0, "crashes": 0}

            def progress(ev: dict) -> None:
                state["frames"] += ev["frames"]
                state["crashes"] += int(ev["crash"])
                bar.set_postfix(frames=state["frames"], crashes=state["crashes"], refresh=False)
                bar.update(1)

            summary = record_to(cfg, root, seeds, progress, overwrite=cfg.dataset.overwrite)
    finally:
        bar.close()
    if (root / "meta" / "info.json").is_file():
        write_dataset_card(root, command)
    how = "interrupted; kept" if summary.interrupted else "recorded"
    before = f" (after the {summary.resumed_from} already there)" if summary.resumed_from else ""
    print(
        f"{how} {summary.episodes} episodes{before}, {summary.frames} frames, "
        f"{summary.crashes} crashes" + (f" -> {summary.root}" if summary.episodes else ""),
        file=sys.stderr,
        flush=True,
    )
    return summary


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``guardian-policy record``; returns the exit status (2: a bad recipe,
    override or dataset folder, printed as ``error: ...``; 130: interrupted)."""
    def record(args: list[str], command: str) -> int:
        return 130 if run(parse_config(args), command=command).interrupted else 0

    return run_recipe_command("record", argv, USAGE, record, "interrupted before recording started")


if __name__ == "__main__":
    sys.exit(main())
