"""Dataset card (``README.md``) of a recorded dataset, written from its own metadata.

The card is LeRobot's own (``lerobot.datasets.utils.create_lerobot_dataset_card``, the one
``LeRobotDataset.push_to_hub`` uploads): Hub front matter (license, tags, task category
``robotics``, the parquet config), its ``meta/info.json`` as the structure, and our
description of how the dataset was made, its features and episodes. ``guardian-policy
record`` writes it when a recording ends; for a dataset recorded otherwise:

    python -m guardian_policy.data.card ROOT --command "guardian-policy record ..."
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from guardian_policy.data import features as F
from guardian_policy.data.features import IMAGE_QUANTIZATION
from guardian_policy.data.metadata import read_episode_meta, read_recording_meta
from guardian_policy.utils.files import atomic_write_text

CARD_NAME = "README.md"
LICENSE = "apache-2.0"
"""The package's license (pyproject.toml); the recordings are its code's output."""
TAGS = ("guardian-policy", "simulation", "flight", "shared-autonomy", "imitation-learning")
"""Tags beside LeRobot's own ``LeRobot``; the env's name (e.g. ``canyonrun``) is added."""
PAPER = 'Yin et al., "Towards Cooperative Flight Control Using Visual-Attention"'
CITATION = """@misc{yin_cooperative_flight_control,
  title  = {Towards Cooperative Flight Control Using Visual-Attention},
  author = {Yin, Lianhao and Chahine, Makram and Wang, Tsun-Hsuan and Seyde, Tim and Liu, Chao
            and Lechner, Mathias and Hasani, Ramin and Rus, Daniela}
}"""


def _size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*")
               if p.is_file() and p.name != CARD_NAME) / 1e6


def _env_tag(env_id: str | None) -> list[str]:
    """``guardian_policy/CanyonRun-v0`` -> ``["canyonrun"]`` (no tag for an unknown env)."""
    if not env_id:
        return []
    return [env_id.rsplit("/", 1)[-1].split("-v")[0].lower()]


def dataset_card(root: str | Path, command: str | None = None, title: str | None = None) -> str:
    """The ``README.md`` of the dataset at ``root``: LeRobot's card with our description.

    Args:
        root: a local LeRobot v3.0 dataset (``meta/info.json``; the package's
            ``meta/guardian_*`` files where present).
        command: the command that recorded it (None: the card points at the config in
            ``meta/guardian_recording.json``).
        title: the card's heading (None: the folder's name).

    Returns:
        the card's text: YAML front matter, then Markdown.

    Raises:
        FileNotFoundError: ``root`` has no ``meta/info.json``.
    """
    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.utils import create_lerobot_dataset_card

    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise FileNotFoundError(f"root must be a LeRobot dataset with meta/info.json. Got {str(root)!r}.")
    info = json.loads(info_path.read_text())
    rec = read_recording_meta(root) or {}
    config = rec.get("config", {})
    repo_id = config.get("dataset", {}).get("repo_id")
    card = create_lerobot_dataset_card(
        tags=[*TAGS, *_env_tag(config.get("env", {}).get("id"))],
        dataset_info=info,
        license=LICENSE,
        # the visualizer badge links the Hub id: none for a dataset that only lives on disk
        repo_id=None if not repo_id or repo_id.startswith("local/") else repo_id,
        dataset_description=_description(root, info, rec, command, title),
        paper=PAPER,
        citation_bibtex=CITATION,
    )
    return str(card).rstrip() + "\n"


def write_dataset_card(root: str | Path, command: str | None = None, title: str | None = None) -> Path:
    """Write :func:`dataset_card` to ``root/README.md``; returns its path."""
    path = Path(root) / CARD_NAME
    atomic_write_text(path, dataset_card(root, command, title))
    return path


def _description(root: Path, info: dict, rec: dict, command: str | None, title: str | None) -> str:
    """Markdown: the command, episodes, frames, fps, features, seeds, per-episode table."""
    episodes = read_episode_meta(root)
    fps = info["fps"]
    frames = info["total_frames"]
    crashes = sum(bool(e.get("crash")) for e in episodes)
    image_key = (rec.get("config", {}).get("env", {}).get("image_key")
                 or F.dataset_image_name(info["features"], f"dataset {root}"))
    made = (["```bash", command, "```"] if command else
            ["Recorded by `guardian-policy record` with the config in "
             "`meta/guardian_recording.json`."])
    lines = [
        f"**{title or root.name}**: a LeRobot v3.0 dataset (lerobot 0.4.4 `LeRobotDataset`) "
        "recorded by `guardian-policy record` (package `guardian_policy`) in simulation.",
        "",
        "### How it was made",
        "",
        *made,
        "",
        f"- episodes: {info['total_episodes']}, frames: {frames} "
        f"({frames / fps:.1f} s of flight at {fps} fps = the control rate)",
    ]
    if episodes:
        lines += [
            f"- crashes: {crashes} of {len(episodes)} episodes",
            f"- seeds: {[e['seed'] for e in episodes]} (episode `i` was reset with the `i`-th)",
        ]
    lines += [
        f"- size: {_size_mb(root):.1f} MB; package version {rec.get('version', '?')}",
        "- per-episode metadata (seed, pilot, env id and kwargs, augmentation): "
        "`meta/guardian_episodes.jsonl`; the whole config: `meta/guardian_recording.json`",
        f"- check that the env code still regenerates it: `python -m guardian_policy.recording.replay "
        f"{root} --episode 0` (errors 0.0 and `same_end` True when it does)",
        "",
        "### Features",
        "",
        "| feature | dtype | shape | names |",
        "|---|---|---|---|",
    ]
    for name, ft in info["features"].items():
        names = ft.get("names")
        lines.append(
            f"| `{name}` | {ft['dtype']} | {tuple(ft['shape'])} | "
            f"{', '.join(map(str, names)) if isinstance(names, list) else ''} |"
        )
    features = info["features"]
    videos = [k for k, ft in features.items() if ft["dtype"] == "video"]
    if videos:
        codec = features[videos[0]].get("info", {}).get("video.codec", "?")
        storage = (
            f"The image feature is video ({codec}, 8 bits, lossy; decode it with PyAV: "
            "`video_backend='pyav'`); `guardian_policy.data.video` states the measured PSNR. "
        )
    else:
        storage = (
            f"The image feature is 8-bit PNG: within {IMAGE_QUANTIZATION:.5f} (0.5/255) of the "
            "recorded float image. "
        )
    float_key = F.float_copy_feature(features, image_key)
    if float_key:
        storage += f"Its float32 copy `{float_key}` reads back exactly. "
    applied = next((k for k in (F.ACTION_APPLIED, F.LEGACY_APPLIED_ACTION) if k in features), None)
    if applied:
        storage += (f"`{F.ACTION}` is the label (the pilot's action at that observation), "
                    f"`{applied}` what flew the aircraft; they differ on `perturbed` frames "
                    "(closed-loop augmentation). ")
    if F.COMPLEMENTARY in "".join(features):
        storage += ("LeRobot leaves the `complementary_info.*` features untyped: its policies "
                    "read the image and the state and predict `action` alone.")
    lines += ["", storage.rstrip()]
    if episodes:
        # reset options (e.g. ForestTarget's start point and season) only where recorded
        with_options = any(e.get("options") for e in episodes)
        extra = " success | reset options |" if with_options else ""
        lines += [
            "",
            "### Episodes",
            "",
            "| episode | seed | frames | crash | cause | waypoints |" + extra,
            "|---|---|---|---|---|---|" + ("---|---|" if with_options else ""),
        ]
        for e in episodes:
            row = (
                f"| {e['episode_index']} | {e['seed']} | {e['length']} | {e['crash']} | "
                f"{e['crash_cause']} | {e['waypoints_caught']} |"
            )
            if with_options:
                row += f" {e.get('success', '')} | {e.get('options') or ''} |"
            lines.append(row)
    lines += [
        "",
        "### Loading",
        "",
        "```python",
        "from guardian_policy.data import SequenceDataset, make_dataloader",
        f"ds = SequenceDataset({str(root)!r}, 32, image_name={image_key!r})   # windows of T = 32",
        "loader = make_dataloader(ds, batch_size=16, seed=0)",
        "```",
        "",
        "or with LeRobot itself: `LeRobotDataset(repo_id, root=...)` (set `HF_HUB_OFFLINE=1` "
        "to read the local copy only).",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("root")
    parser.add_argument("--command", default=None, help="the command that recorded it")
    parser.add_argument("--title", default=None)
    args = parser.parse_args(argv)
    print(f"wrote {write_dataset_card(args.root, args.command, args.title)}")


if __name__ == "__main__":
    main()
