"""Regenerate a recorded episode from its metadata and check it against the dataset.

Each episode's ``meta/guardian_episodes.jsonl`` line holds the env id and kwargs and the
reset seed; with the recorded ``action.applied`` the env flies the same flight again
(envs are deterministic given seed and actions). :func:`replay_episode` does that and
reports how far the regenerated observations are from the stored ones — a check that a
dataset still matches the env code.

    python -m guardian_policy.data.replay datasets/canyon_expert_small --episode 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from guardian_policy.data import features as F
from guardian_policy.data.metadata import read_episode_meta


def replay_episode(root: str | Path, episode: int) -> dict[str, float | int | bool]:
    """Re-fly ``episode`` of the dataset at ``root`` with its seed and applied actions.

    Returns:
        ``frames``; ``max_image_error`` (float copy, or the 8-bit image or video frame if
        there is none: up to 0.5/255, or the codec's error for video);
        ``max_state_error``; ``same_end`` (the regenerated flight ends at the same frame).
    """
    from guardian_policy.data.config import EnvConfig
    from guardian_policy.data.loading import open_dataset, read_columns, read_image_column
    from guardian_policy.data.recorder import make_env

    meta = {m["episode_index"]: m for m in read_episode_meta(root)}
    if episode not in meta:
        raise ValueError(
            f"episode must be an episode of {root} with metadata ({sorted(meta)[:10]}...). "
            f"Got {episode}."
        )
    m = meta[episode]
    ds = open_dataset(root, episodes=[episode])
    image_key = m["env"]["image_key"]
    obs_feature = F.float_feature_key(image_key)
    if obs_feature not in ds.meta.features:
        obs_feature = F.image_feature_key(image_key)
    keys = [F.ACTION_APPLIED, "frame_index"]
    state_key = m["env"].get("state_key")
    if state_key is not None:
        keys.append(F.STATE)
    cols = read_columns(ds, keys)
    recorded = read_image_column(ds, obs_feature)
    recorded = recorded / np.float32(255.0) if recorded.dtype == np.uint8 else recorded

    env = make_env(EnvConfig(**m["env"]))
    try:
        obs, _ = env.reset(seed=m["seed"], options=m.get("options"))
        img_err = state_err = 0.0
        ended_at = None
        for k, action in enumerate(cols[F.ACTION_APPLIED]):
            img_err = max(img_err, float(np.abs(obs[image_key] - recorded[k]).max()))
            if state_key is not None:
                state_err = max(state_err, float(np.abs(obs[state_key] - cols[F.STATE][k]).max()))
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                ended_at = k
                break
    finally:
        env.close()
    n = len(cols["frame_index"])
    last = n - 1
    same_end = ended_at == last or (ended_at is None and m.get("max_steps") == n)
    return {
        "frames": n,
        "max_image_error": img_err,
        "max_state_error": state_err,
        "same_end": bool(same_end),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("root")
    parser.add_argument("--episode", type=int, default=0)
    args = parser.parse_args(argv)
    out = replay_episode(args.root, args.episode)
    print(out)
    return out


if __name__ == "__main__":
    main()
