"""Quantitative comparison of saliency maps (the paper's CfC-vs-LSTM attention, in numbers).

The paper shows CfC attention maps that stay on the waypoint and keep their shape under
noise, where the LSTM's wander. These functions make that measurable on batches of maps
``(N, H, W)`` (torch tensors or numpy arrays, non-negative weights as DESIGN.md has
attention maps); each returns a numpy float64 array ``(N,)``:

- :func:`mass_near`: the share of the saliency mass within a radius of a mask (the
  visible waypoint's pixels): does the network look at the target?
- :func:`saliency_entropy`: normalized Shannon entropy: focused (0) or diffuse (1)?
- :func:`ssim`: structural similarity of two maps (Wang et al. 2004);
- :func:`stability_under_noise`: the SSIM between a policy's saliency on clean inputs and
  on noisy ones: does its attention hold under perturbation?
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from scipy import ndimage

__all__ = ["mass_near", "saliency_entropy", "ssim", "stability_under_noise"]

ArrayLike = torch.Tensor | np.ndarray

# Wang et al. (2004): C1 = (K1 L)^2, C2 = (K2 L)^2 with L the data range.
K1, K2 = 0.01, 0.03
GAUSSIAN_SIGMA = 1.5  # Wang et al.'s window: a Gaussian of sigma 1.5 px


def _maps(name: str, value: object, *, nonnegative: bool = True) -> np.ndarray:
    """``(N, H, W)`` (or ``(H, W)``, taken as ``N = 1``) -> float64 numpy ``(N, H, W)``."""
    if isinstance(value, torch.Tensor):
        arr = value.detach().cpu().to(torch.float64).numpy()
    elif isinstance(value, np.ndarray):
        if not (np.issubdtype(value.dtype, np.number) or value.dtype == np.bool_):
            raise TypeError(f"{name} must hold numbers. Got dtype {value.dtype}.")
        arr = value.astype(np.float64)
    else:
        raise TypeError(f"{name} must be a torch.Tensor or numpy array. "
                        f"Got {type(value).__name__}.")
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.size == 0:
        raise ValueError(f"{name} must have shape (N, H, W) (or (H, W)) and not be empty. "
                         f"Got shape {tuple(arr.shape)}.")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite. Got {int((~np.isfinite(arr)).sum())} NaN or "
                         f"inf entries in an array of shape {arr.shape}.")
    if nonnegative and (arr < 0).any():
        raise ValueError(f"{name} must be non-negative (attention weights). "
                         f"Got a minimum of {arr.min():.4g}.")
    return arr


def mass_near(saliency: ArrayLike, mask: ArrayLike, radius_px: float) -> np.ndarray:
    """Share of each map's saliency mass within ``radius_px`` of a True pixel of ``mask``.

    A pixel counts as near when the Euclidean distance between its center and the center
    of some True pixel of the mask is at most ``radius_px`` (0: the mask's pixels only).

    Args:
        saliency: ``(N, H, W)`` non-negative maps.
        mask: ``(N, H, W)`` bool (or 0/1), e.g. the visible waypoint's pixels
            (CanyonRun's ray-image channel 1 ``> 0.5``).
        radius_px: radius in pixels, ``>= 0``.

    Returns:
        ``(N,)`` in [0, 1]; NaN where the mask is empty or the map has no mass.
    """
    s = _maps("saliency", saliency)
    m = _maps("mask", mask) > 0.5
    if m.shape != s.shape:
        raise ValueError(f"mask must have the shape of saliency {s.shape}. Got {m.shape}.")
    r = float(radius_px)
    if not (math.isfinite(r) and r >= 0):
        raise ValueError(f"radius_px must be a finite number >= 0. Got {radius_px}.")
    out = np.full(len(s), np.nan)
    total = s.reshape(len(s), -1).sum(axis=1)
    for i in range(len(s)):
        if not m[i].any() or total[i] <= 0:
            continue
        # distance of every pixel to the nearest True pixel of the mask (0 on the mask)
        dist = ndimage.distance_transform_edt(~m[i])
        out[i] = s[i][dist <= r + 1e-9].sum() / total[i]
    return out


def saliency_entropy(saliency: ArrayLike) -> np.ndarray:
    """Normalized Shannon entropy of each map taken as a distribution over its pixels.

    ``H = -sum p log p / log(H W)`` with ``p = s / sum(s)``: 0 for all mass on one pixel,
    1 for a uniform map (a single-pixel map reads 0).

    Args:
        saliency: ``(N, H, W)`` non-negative maps.

    Returns:
        ``(N,)`` in [0, 1]; NaN for all-zero maps.
    """
    s = _maps("saliency", saliency)
    flat = s.reshape(len(s), -1)
    total = flat.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = flat / total
        plogp = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
    h = -plogp.sum(axis=1)
    n = flat.shape[1]
    h = h / math.log(n) if n > 1 else np.zeros_like(h)
    h = np.clip(h, 0.0, 1.0)  # rounding can leave a uniform map at 1 + 1e-16
    h[total[:, 0] <= 0] = np.nan
    return h


def _window(win: int, height: int, width: int) -> int:
    if not (isinstance(win, int | np.integer) and win >= 3 and win % 2 == 1):
        raise ValueError(f"win must be an odd integer >= 3. Got {win!r}.")
    small = min(height, width)
    if small < 3:
        raise ValueError(f"a and b must be at least 3 x 3 pixels for SSIM. Got {height} x {width}.")
    # Small maps: the largest odd window that fits.
    return int(min(win, small if small % 2 else small - 1))


def ssim(a: ArrayLike, b: ArrayLike, data_range: float = 1.0, win: int = 7, *,
         gaussian: bool = False) -> np.ndarray:
    """Mean structural similarity of map pairs (Wang et al. 2004).

    Local statistics over a ``win x win`` window (uniform, or with ``gaussian`` a
    Gaussian of ``sigma = 1.5`` cut at the window), ``K1 = 0.01``, ``K2 = 0.03``::

        SSIM = (2 mu_a mu_b + C1) (2 s_ab + C2) / ((mu_a^2 + mu_b^2 + C1) (s_a^2 + s_b^2 + C2))

    averaged over the pixels whose window lies inside the image (filters reflect at the
    border). The conventions are those of ``skimage.metrics.structural_similarity``
    (sample covariance for the uniform window, population for the Gaussian one), so the
    numbers agree with it.

    Args:
        a, b: ``(N, H, W)`` maps (any sign), ``H, W >= 3``.
        data_range: ``L``, the range of the values (1 for maps in [0, 1]).
        win: odd window size ``>= 3``; shrunk to the largest odd size that fits a small map.
        gaussian: Gaussian instead of uniform weights.

    Returns:
        ``(N,)``, 1 for identical maps.
    """
    x = _maps("a", a, nonnegative=False)
    y = _maps("b", b, nonnegative=False)
    if x.shape != y.shape:
        raise ValueError(f"a and b must have the same shape. Got {x.shape} and {y.shape}.")
    L = float(data_range)
    if not (math.isfinite(L) and L > 0):
        raise ValueError(f"data_range must be a finite positive number. Got {data_range}.")
    w = _window(win, x.shape[1], x.shape[2])
    if gaussian:
        radius = (w - 1) // 2

        def filt(z: np.ndarray) -> np.ndarray:
            return ndimage.gaussian_filter(z, sigma=(0.0, GAUSSIAN_SIGMA, GAUSSIAN_SIGMA),
                                           truncate=radius / GAUSSIAN_SIGMA, mode="reflect")

        cov_norm = 1.0
    else:
        def filt(z: np.ndarray) -> np.ndarray:
            return ndimage.uniform_filter(z, size=(1, w, w), mode="reflect")

        n = w * w
        cov_norm = n / (n - 1.0)  # unbiased local (co)variances
    mu_x, mu_y = filt(x), filt(y)
    v_x = cov_norm * (filt(x * x) - mu_x * mu_x)
    v_y = cov_norm * (filt(y * y) - mu_y * mu_y)
    v_xy = cov_norm * (filt(x * y) - mu_x * mu_y)
    C1, C2 = (K1 * L) ** 2, (K2 * L) ** 2
    s = ((2 * mu_x * mu_y + C1) * (2 * v_xy + C2)
         / ((mu_x * mu_x + mu_y * mu_y + C1) * (v_x + v_y + C2)))
    pad = (w - 1) // 2
    return s[:, pad:s.shape[1] - pad, pad:s.shape[2] - pad].mean(axis=(1, 2))


def _unit_max(maps: np.ndarray) -> np.ndarray:
    """Scale each map to a maximum of 1 (all-zero maps stay zero)."""
    peak = maps.reshape(len(maps), -1).max(axis=1)[:, None, None]
    return np.divide(maps, peak, out=np.zeros_like(maps), where=peak > 0)


def stability_under_noise(policy_fn: Callable[[torch.Tensor], ArrayLike],
                          observations: ArrayLike, noise_std: float, n_draws: int = 8,
                          seed: int = 0, *, win: int = 7) -> np.ndarray:
    """How much a policy's saliency keeps its structure under observation noise.

    For each draw, Gaussian noise of ``noise_std`` is added to the observations (clamped
    back to [0, 1], the observation range); the SSIM between the saliency on the clean
    and on the noisy input is averaged over the draws. Saliency scales are arbitrary, so
    each map is scaled to a maximum of 1 first and SSIM uses ``data_range = 1``.

    Args:
        policy_fn: ``observations (N, C, H, W) float32 tensor -> saliency (N, H', W')``
            (tensor or array). A recurrent policy's state is the caller's business: pass a
            function that evaluates each frame from the same state.
        observations: ``(N, C, H, W)`` in [0, 1] (tensor or array).
        noise_std: standard deviation of the noise, ``>= 0``.
        n_draws: number of noise draws, ``>= 1``.
        seed: seed of the noise (a CPU ``torch.Generator``).
        win: SSIM window (see :func:`ssim`).

    Returns:
        ``(N,)`` mean SSIM; 1 for a saliency that does not change.
    """
    if not callable(policy_fn):
        raise TypeError(f"policy_fn must be callable. Got {type(policy_fn).__name__}.")
    if isinstance(observations, np.ndarray):
        obs = torch.from_numpy(np.asarray(observations, dtype=np.float32))
    elif isinstance(observations, torch.Tensor):
        obs = observations.detach()
    else:
        raise TypeError(f"observations must be a torch.Tensor or numpy array. "
                        f"Got {type(observations).__name__}.")
    if obs.ndim != 4 or obs.numel() == 0:
        raise ValueError(f"observations must have shape (N, C, H, W). Got {tuple(obs.shape)}.")
    if not obs.is_floating_point():
        obs = obs.float()
    std = float(noise_std)
    if not (math.isfinite(std) and std >= 0):
        raise ValueError(f"noise_std must be a finite number >= 0. Got {noise_std}.")
    if not (isinstance(n_draws, int | np.integer) and n_draws >= 1):
        raise ValueError(f"n_draws must be a positive integer. Got {n_draws!r}.")
    gen = torch.Generator().manual_seed(int(seed))

    def saliency_of(x: torch.Tensor) -> np.ndarray:
        sal = _maps("policy_fn(observations)", policy_fn(x))
        if len(sal) != len(obs):
            raise ValueError(f"policy_fn must return one map per observation ({len(obs)}). "
                             f"Got shape {sal.shape}.")
        return _unit_max(sal)

    clean = saliency_of(obs)
    total = np.zeros(len(obs))
    for _ in range(n_draws):
        noise = torch.randn(obs.shape, generator=gen, dtype=obs.dtype).to(obs.device)
        total += ssim(clean, saliency_of((obs + std * noise).clamp(0.0, 1.0)), 1.0, win)
    return total / n_draws
