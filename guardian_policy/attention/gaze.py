"""Attention maps from gaze points (eye tracker or simulated pilot)."""

from __future__ import annotations

import torch

from guardian_policy.attention.centers import pixel_grid
from guardian_policy.utils.checks import check_range, check_tensor


def gaze_to_map(
    points: torch.Tensor,
    valid: torch.Tensor | None,
    size: tuple[int, int],
    sigma: float = 0.05,
) -> torch.Tensor:
    """Gaussian attention map around gaze points.

    Args:
        points: gaze in normalized (x, y), origin top-left: (B, 2) for one sample per map or
            (B, K, 2) for K fixations summed into one map.
        valid: (B,) or (B, K) bool; invalid samples (blinks, dropouts, NaN, outside [0, 1])
            contribute nothing. ``None``: all valid.
        size: ``(H, W)`` of the map.
        sigma: standard deviation in normalized units along each axis (0.05 is about one
            degree of visual angle on a 20-degree-wide view).

    Returns:
        maps (B, H, W), peak 1 per valid sample; all zeros where no sample is valid.
    """
    check_tensor("points", points, ndim=(2, 3), shape=(2,), finite=False)
    check_range("sigma", sigma, 0.0, low_open=True)
    if len(size) != 2 or min(size) < 1:
        raise ValueError(f"size must be (H, W) with positive sizes. Got {tuple(size)}.")
    if points.ndim == 2:
        points = points.unsqueeze(1)
        if valid is not None:
            valid = valid.reshape(-1, 1)
    ok = torch.isfinite(points).all(-1) & (points >= 0).all(-1) & (points <= 1).all(-1)
    if valid is not None:
        if valid.shape != ok.shape:
            raise ValueError(f"valid must have shape {tuple(ok.shape)}. Got {tuple(valid.shape)}.")
        ok = ok & valid.bool()
    xs, ys = pixel_grid(size[0], size[1], device=points.device, dtype=points.dtype)
    p = torch.where(ok.unsqueeze(-1), points, torch.zeros_like(points))
    gx = torch.exp(-0.5 * ((xs - p[..., :1]) / sigma) ** 2)  # (B, K, W)
    gy = torch.exp(-0.5 * ((ys - p[..., 1:]) / sigma) ** 2)  # (B, K, H)
    maps = gy.unsqueeze(-1) * gx.unsqueeze(-2) * ok[..., None, None].to(points.dtype)
    return maps.sum(1)
