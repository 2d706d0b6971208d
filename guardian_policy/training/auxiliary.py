"""The future-state auxiliary loss of behaviour cloning (``TrainConfig.aux``).

The demonstrator's decisions that the image resolves poorly (CanyonRun: the side of an
obstacle it passes, chosen 500-700 m ahead) show in where it flies over the next seconds. A
linear head on the policy's recurrent states learns to predict that, from frames whose labels
are known for the whole episode, so that the shared backbone and core carry the decision
(an auxiliary task in the sense of Jaderberg et al. 2017, on privileged targets the policy
never reads). The head is a plain ``nn.Linear`` on the states (B, T, S) -> (B, T, D), built
by the training loop; nothing of it is saved in the policy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from guardian_policy.data.features import STATE

AUX_TARGET, AUX_VALID = "aux_target", "aux_valid"
"""Batch keys of the targets (B, T, D) and of where they exist (B, T, D) bool."""


def aux_columns(cfg: Any, frames: Any, train_episodes: Sequence[int]) -> dict[str, np.ndarray]:
    """The per-row columns ``{AUX_TARGET, AUX_VALID}`` of ``frames`` that ``cfg`` (an
    ``AuxConfig``) asks for, the targets divided by their standard deviation over
    ``train_episodes``; what ``SequenceDataset(extra=...)`` cuts into windows."""
    if STATE not in frames.columns:
        raise ValueError(f"aux.weight is on but dataset {frames.root} has no {STATE} to predict.")
    state = frames.columns[STATE]
    if max(cfg.state_indices) >= state.shape[1]:
        raise ValueError(f"aux.state_indices must be entries of {STATE} (size {state.shape[1]} in "
                         f"{frames.root}). Got {cfg.state_indices}.")
    horizons = [max(1, round(h * frames.fps)) for h in cfg.horizons_s]
    targets, valid = future_state_targets(state, frames.episodes, cfg.state_indices, horizons)
    rows = np.concatenate([np.arange(*frames.episodes[e]) for e in train_episodes])
    return {AUX_TARGET: targets / target_scale(targets, valid, rows), AUX_VALID: valid}


def future_state_targets(state: np.ndarray, episodes: Mapping[int, tuple[int, int]],
                         indices: Sequence[int], horizons: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """``state[t + h, i] - state[t, i]`` of every row ``t`` for each entry ``i`` and horizon ``h``.

    Args:
        state: (N, S_env) the dataset's state vectors, rows in dataset order.
        episodes: episode -> (first row, end row), as :class:`~guardian_policy.data.loading.Frames`.
        indices: the entries ``i`` (each < S_env).
        horizons: the horizons ``h`` in frames (each >= 1).

    Returns:
        ``(targets (N, D) float32, valid (N, D) bool)``, ``D = len(indices) * len(horizons)``,
        column ``j * len(horizons) + k`` for entry ``indices[j]`` at ``horizons[k]``; a target
        whose ``t + h`` lies past its episode's end is 0 and not valid.
    """
    state = np.asarray(state)
    if state.ndim != 2 or (len(indices) and max(indices) >= state.shape[1]):
        raise ValueError(f"indices must be entries of the state vectors (N, {state.shape[-1]}). "
                         f"Got {list(indices)} for state of shape {state.shape}.")
    if not horizons or min(horizons) < 1:
        raise ValueError(f"horizons must be at least one frame each. Got {list(horizons)}.")
    picked = state[:, list(indices)].astype(np.float64)  # (N, I)
    n, d = len(state), len(indices) * len(horizons)
    targets, valid = np.zeros((n, d), np.float32), np.zeros((n, d), bool)
    for start, end in episodes.values():
        for k, h in enumerate(horizons):
            if end - start <= h:
                continue
            cols = [j * len(horizons) + k for j in range(len(indices))]
            rows = slice(start, end - h)
            targets[rows, cols] = picked[start + h:end] - picked[rows]
            valid[rows, cols] = True
    return targets, valid


def target_scale(targets: np.ndarray, valid: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(D,) float32 standard deviation of each column's valid targets over ``rows`` (the
    training episodes' rows); 1 where a column has fewer than two or no spread."""
    t, v = targets[rows], valid[rows]
    scale = np.ones(targets.shape[1], np.float32)
    for c in range(targets.shape[1]):
        x = t[v[:, c], c]
        if len(x) >= 2 and float(x.std()) > 1e-8:
            scale[c] = float(x.std())
    return scale


def future_state_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
                      weights: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the valid entries of the frames that count.

    Args:
        pred, target: (B, T, D).
        valid: (B, T, D) bool, the targets that exist.
        weights: (B, T) the frames' loss mask (bool or float).

    Returns:
        a scalar; 0 (with a gradient) where nothing is valid.
    """
    w = valid.to(pred.dtype) * weights.to(pred.dtype).unsqueeze(-1)
    return ((pred - target) ** 2 * w).sum() / w.sum().clamp_min(1.0)
