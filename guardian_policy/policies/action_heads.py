"""Action heads: the recurrent core's output ``y`` -> a bounded action, and their training losses.

Every head is an ``nn.Linear`` itself, so its parameters are ``action_head.weight`` and
``action_head.bias`` in the policy's state dict (the names of the shipped checkpoints). A head
has three parts:

- ``forward(y) -> z``: the raw head output the loss is taken on;
- ``decode(z) -> action``: the action flown, within ``[low, high]``;
- ``loss(z, target, mask) -> scalar``: the behaviour-cloning loss over the masked frames.

``TanhHead`` regresses the action (MSE). ``BinnedHead`` classifies each action dimension into
``K`` bins and decodes around the most probable one, so that an expert who holds full stick
left on some flights and full stick right on others is cloned as one of the two, not as the
stick-centred average of both.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

ACTION_HEADS = ("tanh", "binned")


def masked_mean(per_frame: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``per_frame`` (B, T) over the frames where ``mask`` (B, T) bool is True; 0 if none.

    A float ``mask`` gives the weighted mean ``sum(w x) / sum(w)`` (the sum clamped at 1)."""
    m = mask.to(per_frame.dtype)
    return (per_frame * m).sum() / m.sum().clamp(min=1.0)


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the frames where ``mask`` is True.

    Args:
        pred, target: (B, T, A).
        mask: (B, T) bool (False on end padding and burn-in).
    """
    return masked_mean((pred - target).pow(2).mean(-1), mask)


def _bounds(low: list[float], high: list[float]) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.tensor(low, dtype=torch.float32), torch.tensor(high, dtype=torch.float32)


class TanhHead(nn.Linear):
    """Regression head: ``z = W y + b`` (A values), ``action = mid + half_width * tanh(z)``.

    ``mid = (high + low) / 2`` and ``half_width = (high - low) / 2`` map tanh's (-1, 1) onto the
    action bounds. Loss: MSE of the decoded action (:func:`masked_mse`).

    Args:
        in_features: width of the core output ``y``.
        low, high: (A,) action bounds.
    """

    loss_name = "mse"

    def __init__(self, in_features: int, low: list[float], high: list[float]) -> None:
        super().__init__(in_features, len(low))
        lo, hi = _bounds(low, high)
        # derived from the config: not saved, so the state dict holds only weight and bias
        self.register_buffer("mid", (hi + lo) / 2, persistent=False)
        self.register_buffer("half_width", (hi - lo) / 2, persistent=False)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """(..., A) pre-activations -> (..., A) action."""
        return self.mid + self.half_width * torch.tanh(z)

    def loss(self, z: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Masked MSE of ``decode(z)`` (B, T, A) against ``target`` (B, T, A); ``mask`` (B, T) bool."""
        return masked_mse(self.decode(z), target, mask)


class BinnedHead(nn.Linear):
    """Classification head: ``K`` logits per action dimension over evenly spaced bin centers.

    With ``c_a = linspace(low_a, high_a, K)`` the centers of dimension ``a``::

        logits = (W y + b).view(..., A, K)
        p      = softmax(logits, -1)
        k*     = argmax_k p_k                                  (the first one on ties)
        S      = {k : |k - k*| <= window}
        action = sum_{k in S} p_k c_k / sum_{k in S} p_k

    The decode is local to the strongest mode: a bimodal ``p`` gives (a refinement of) its
    higher peak, never the value between the peaks that a mean over all bins would give.

    Loss: cross-entropy against the two-hot target of :meth:`two_hot`, averaged over the action
    dimensions and the masked frames.

    Args:
        in_features: width of the core output ``y``.
        low, high: (A,) action bounds.
        bins: K >= 3, bins per dimension (centers include both bounds).
        window: decode half-width in bins (0: the argmax center alone).
    """

    loss_name = "cross_entropy"

    def __init__(self, in_features: int, low: list[float], high: list[float], bins: int, window: int) -> None:
        super().__init__(in_features, len(low) * bins)
        self.action_dim, self.bins, self.window = len(low), bins, window
        lo, hi = _bounds(low, high)
        # linspace puts both end centers exactly on the bounds, where the expert's saturated
        # stick inputs sit
        centers = torch.stack([torch.linspace(float(a), float(b), bins) for a, b in zip(lo, hi, strict=True)])
        self.register_buffer("centers", centers, persistent=False)  # (A, K)
        self.register_buffer("low", lo, persistent=False)
        self.register_buffer("high", hi, persistent=False)

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        """(..., in_features) -> (..., A, K) logits."""
        return super().forward(y).unflatten(-1, (self.action_dim, self.bins))

    def decode(self, logits: torch.Tensor) -> torch.Tensor:
        """(..., A, K) logits -> (..., A) action: probability-weighted mean of the centers within
        ``window`` bins of the argmax."""
        p = torch.softmax(logits, -1)
        k = torch.arange(self.bins, device=logits.device)
        near = (k - p.argmax(-1, keepdim=True)).abs() <= self.window  # (..., A, K)
        w = p * near
        centers = self.centers.to(p.dtype)
        # the argmax bin alone has p >= 1/K, so the window's mass is never zero
        return (w * centers).sum(-1) / w.sum(-1)

    def two_hot(self, target: torch.Tensor) -> torch.Tensor:
        """(..., A) actions -> (..., A, K) target distributions.

        The target, clipped to the bounds, falls between neighbouring centers ``c_i <= t <= c_{i+1}``;
        its mass is split as ``1 - w`` on ``c_i`` and ``w = (t - c_i) / (c_{i+1} - c_i)`` on
        ``c_{i+1}``, so ``sum_k q_k c_k = t`` exactly (in exact arithmetic).
        """
        centers = self.centers.to(target.dtype)
        t = torch.maximum(torch.minimum(target, self.high.to(target.dtype)), self.low.to(target.dtype))
        # counting the centers at or below t, rather than dividing by the bin width, keeps
        # c_i <= t <= c_{i+1} exact in floating point; t = high falls in the last interval (w = 1)
        i = ((t.unsqueeze(-1) >= centers).sum(-1) - 1).clamp(0, self.bins - 2)
        c = centers.expand(*t.shape, self.bins)
        c_lo = c.gather(-1, i.unsqueeze(-1)).squeeze(-1)
        c_hi = c.gather(-1, (i + 1).unsqueeze(-1)).squeeze(-1)
        w = ((t - c_lo) / (c_hi - c_lo)).unsqueeze(-1)
        below = F.one_hot(i, self.bins).to(target.dtype)
        above = F.one_hot(i + 1, self.bins).to(target.dtype)
        return (1 - w) * below + w * above

    def loss(self, logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Cross-entropy ``-sum_k q_k log p_k`` of the (B, T, A, K) logits against the two-hot
        ``q`` of ``target`` (B, T, A), mean over A, then over the frames where ``mask`` (B, T) is True."""
        q = self.two_hot(target.to(logits.dtype))
        per_dim = -(q * F.log_softmax(logits, -1)).sum(-1)  # (B, T, A)
        return masked_mean(per_dim.mean(-1), mask)


ActionHead = TanhHead | BinnedHead


def build_action_head(kind: str, in_features: int, low: list[float], high: list[float], *,
                      bins: int = 21, window: int = 2) -> ActionHead:
    """The head named ``kind`` (one of :data:`ACTION_HEADS`); ``bins`` and ``window`` serve ``"binned"``."""
    if kind == "tanh":
        return TanhHead(in_features, low, high)
    if kind == "binned":
        return BinnedHead(in_features, low, high, bins, window)
    raise ValueError(f"action_head must be one of {ACTION_HEADS}. Got {kind!r}.")
