"""Weighted attention centers and their distance (the paper's intervention feature).

Coordinates are normalized image coordinates (x, y) in [0, 1] x [0, 1], origin top-left,
pixel centers at ``(j + 0.5) / W`` and ``(i + 0.5) / H``.
"""

from __future__ import annotations

import functools

import torch

from guardian_policy.utils.checks import check_tensor


@functools.lru_cache(maxsize=64)
def pixel_grid(height: int, width: int, *, device=None, dtype=torch.float32):
    """Normalized pixel-center coordinates: ``(xs (W,), ys (H,))`` (cached: read-only)."""
    xs = (torch.arange(width, device=device, dtype=dtype) + 0.5) / width
    ys = (torch.arange(height, device=device, dtype=dtype) + 0.5) / height
    return xs, ys


def attention_center(
    maps: torch.Tensor, *, return_valid: bool = False
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """Weighted center ``d = sum(w_i x_i) / sum(w_i)`` of each attention map.

    Args:
        maps: non-negative weights (B, H, W) (or (H, W) for one map).
        return_valid: also return the validity mask.

    Returns:
        centers (B, 2) as (x, y); NaN where a map has zero mass. With ``return_valid``,
        ``(centers, valid)`` where ``valid`` (B,) is False for zero-mass maps.
    """
    check_tensor("maps", maps, ndim=(2, 3))
    if bool((maps < 0).any()):
        raise ValueError(f"maps must be non-negative attention weights. Got min {float(maps.min())}.")
    squeeze = maps.ndim == 2
    centers, valid = weighted_center(maps.unsqueeze(0) if squeeze else maps)
    if squeeze:
        centers, valid = centers[0], valid[0]
    return (centers, valid) if return_valid else centers


def weighted_center(maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`attention_center` of (B, H, W) without checks: ``(centers (B, 2), valid (B,))``."""
    xs, ys = pixel_grid(maps.shape[-2], maps.shape[-1], device=maps.device, dtype=maps.dtype)
    # the center does not change with the scale of the weights; dividing by the peak keeps
    # subnormal or huge weights from underflowing or overflowing the sums
    peak = maps.amax((-2, -1), keepdim=True)
    maps = maps / torch.where(peak > 0, peak, torch.ones_like(peak))
    mass = maps.sum((-2, -1))  # (B,)
    valid = mass > 0
    safe = torch.where(valid, mass, torch.ones_like(mass))
    cx = (maps.sum(-2) * xs).sum(-1) / safe
    cy = (maps.sum(-1) * ys).sum(-1) / safe
    centers = torch.stack([cx, cy], -1)
    centers = torch.where(valid.unsqueeze(-1), centers, torch.full_like(centers, float("nan")))
    return centers, valid


def attention_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Euclidean distance of two sets of centers ``(..., 2)`` -> ``(...)``; NaN propagates."""
    check_tensor("a", a, shape=(2,), finite=False)
    check_tensor("b", b, shape=(2,), finite=False)
    return torch.linalg.vector_norm(a - b, dim=-1)
