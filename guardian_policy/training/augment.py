"""Image augmentation of training batches, reproducible from a ``torch.Generator``.

Raycast images (depth, semantic channels) get additive Gaussian noise clamped back to
[0, 1]; RGB images also get per-sequence brightness, contrast and saturation jitter (one
factor per sequence, so a window stays temporally consistent, as the camera would be).
Every draw comes from the generator given, which the trainer seeds from ``(seed, step,
rank)``: a resumed run sees exactly the noise the unbroken run saw.
"""

from __future__ import annotations

import torch

from guardian_policy.training.config import AugmentConfig

# ITU-R BT.601 luma weights, as torchvision's rgb_to_grayscale uses
_LUMA = (0.299, 0.587, 0.114)


def _factor(amount: float, shape: tuple[int, ...], gen: torch.Generator, like: torch.Tensor):
    """Per-sequence factors uniform in [1 - amount, 1 + amount], shaped to broadcast."""
    u = torch.rand(shape, generator=gen, dtype=like.dtype, device="cpu").to(like.device)
    return 1.0 + amount * (2.0 * u - 1.0)


def augment_images(
    obs: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator, *, rgb: bool = False
) -> torch.Tensor:
    """Augmented copy of a batch of image sequences.

    Args:
        obs: (B, T, C, H, W) float images in [0, 1].
        cfg: the amounts (``noise_std``; ``brightness``/``contrast``/``saturation`` when ``rgb``).
        gen: the source of every random draw (CPU generator).

    Keyword Args:
        rgb: the images are RGB (C = 3 colour channels): apply the colour jitter too.

    Returns:
        (B, T, C, H, W) float images in [0, 1].
    """
    if obs.ndim != 5:
        raise ValueError(f"obs must be (B, T, C, H, W). Got shape {tuple(obs.shape)}.")
    if not isinstance(gen, torch.Generator):
        raise TypeError(f"gen must be a torch.Generator. Got {type(gen).__name__}.")
    if rgb and obs.shape[2] != 3:
        raise ValueError(f"rgb augmentation needs C = 3 channels. Got C = {obs.shape[2]}.")
    out = obs
    b = obs.shape[0]
    per_seq = (b, 1, 1, 1, 1)
    if rgb and cfg.brightness > 0:
        out = out * _factor(cfg.brightness, per_seq, gen, out)
    if rgb and cfg.contrast > 0:
        luma = sum(w * out[:, :, i] for i, w in enumerate(_LUMA))  # (B, T, H, W)
        mean = luma.mean(dim=(-2, -1), keepdim=True).unsqueeze(2)  # (B, T, 1, 1, 1)
        out = mean + _factor(cfg.contrast, per_seq, gen, out) * (out - mean)
    if rgb and cfg.saturation > 0:
        gray = sum(w * out[:, :, i] for i, w in enumerate(_LUMA)).unsqueeze(2)  # (B, T, 1, H, W)
        out = gray + _factor(cfg.saturation, per_seq, gen, out) * (out - gray)
    if cfg.noise_std > 0:
        noise = torch.randn(obs.shape, generator=gen, dtype=obs.dtype, device="cpu")
        out = out + cfg.noise_std * noise.to(obs.device)
    if out is obs:
        return obs
    return out.clamp_(0.0, 1.0)
