"""Dataset card (``README.md``) of a recorded dataset, written from its own metadata.

python -m guardian_policy.data.card ROOT --command "guardian-policy record ..."
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from guardian_policy.data.features import IMAGE_QUANTIZATION
from guardian_policy.data.metadata import read_episode_meta, read_recording_meta


def _size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6


def dataset_card(root: str | Path, command: str, title: str | None = None) -> str:
    """Markdown card: the command, episodes, frames, fps, features, seeds, per-episode table."""
    root = Path(root)
    info = json.loads((root / "meta" / "info.json").read_text())
    episodes = read_episode_meta(root)
    rec = read_recording_meta(root) or {}
    fps = info["fps"]
    frames = info["total_frames"]
    crashes = sum(e["crash"] for e in episodes)
    image_key = rec.get("config", {}).get("env", {}).get("image_key", "raycast")
    lines = [
        f"# {title or root.name}",
        "",
        "A LeRobot v3.0 dataset (lerobot 0.4.4 `LeRobotDataset`, local, no hub) recorded by "
        "`guardian_policy.data.record`.",
        "",
        "## How it was made",
        "",
        "```bash",
        command,
        "```",
        "",
        f"- episodes: {info['total_episodes']}, frames: {frames} "
        f"({frames / fps:.1f} s of flight at {fps} fps = the control rate)",
        f"- crashes: {crashes} of {len(episodes)} episodes",
        f"- seeds: {[e['seed'] for e in episodes]} (episode `i` was reset with the `i`-th)",
        f"- size: {_size_mb(root):.1f} MB; package version {rec.get('version', '?')}",
        "- per-episode metadata (seed, pilot, env id and kwargs, augmentation): "
        "`meta/guardian_episodes.jsonl`; the whole config: `meta/guardian_recording.json`",
        f"- check that the env code still regenerates it: `python -m guardian_policy.data.replay "
        f"{root} --episode 0` (errors 0.0 and `same_end` True when it does)",
        "",
        "## Features",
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
    videos = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    if videos:
        codec = info["features"][videos[0]].get("info", {}).get("video.codec", "?")
        storage = (
            f"The image feature is video ({codec}, 8 bits, lossy; decode it with PyAV: "
            "`video_backend='pyav'`); `guardian_policy.data.video` states the measured PSNR. "
        )
    else:
        storage = (
            f"The image feature is 8-bit PNG: within {IMAGE_QUANTIZATION:.5f} (0.5/255) of the "
            "recorded float image. "
        )
    if any(k.startswith("observation.") and ft["dtype"] == "float32" and len(ft["shape"]) == 3
           for k, ft in info["features"].items()):
        storage += "The float32 copy reads back exactly. "
    lines += [
        "",
        storage + "`action` is the label "
        "(the pilot's action at that observation), `action.applied` what flew the aircraft; "
        "they differ on `perturbed` frames (closed-loop augmentation).",
        "",
        "## Episodes",
        "",
    ]
    # reset options (e.g. ForestTarget's start point and season) only where recorded
    with_options = any(e.get("options") for e in episodes)
    extra = " success | reset options |" if with_options else ""
    lines += [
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
        "## Loading",
        "",
        "```python",
        "from guardian_policy.data import SequenceDataset, make_dataloader, split_episodes",
        f"ds = SequenceDataset({str(root)!r}, 32, image_name={image_key!r})   # windows of T = 32",
        "loader = make_dataloader(ds, batch_size=16, seed=0)",
        "```",
        "",
        "or with LeRobot itself: `LeRobotDataset(repo_id, root=...)` (set `HF_HUB_OFFLINE=1`).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("root")
    parser.add_argument("--command", required=True, help="the command that recorded it")
    parser.add_argument("--title", default=None)
    args = parser.parse_args(argv)
    path = Path(args.root) / "README.md"
    path.write_text(dataset_card(args.root, args.command, args.title))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
