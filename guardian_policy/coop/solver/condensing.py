"""Condensed prediction matrices of a linear model over the horizon H_p.

For ``x_{i+1} = A x_i + B u_i`` and ``y_i = C x_i`` the outputs ``y_1 .. y_H`` stacked as
``Y`` (length ``H * p``) are an affine function of the stacked inputs ``U = (u_0 .. u_{H-1})``
(length ``H * m``) and of the initial state ``x_0``::

    Y = Phi x_0 + Gamma U,   Phi[i] = C A^(i+1),   Gamma[i, j] = C A^(i-j) B  (j <= i, else 0)

(block indices from 0). The cooperative QP eliminates the states this way ("condensed"
formulation): its only variables are the inputs, its output constraints are rows of Gamma.
Everything is plain torch, so gradients flow back to ``A``, ``B`` and ``C``.
"""

from __future__ import annotations

import torch


def prediction_matrices(
    A: torch.Tensor, B: torch.Tensor, C: torch.Tensor, horizon: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Prediction matrices ``Phi`` and ``Gamma`` with ``Y = Phi x_0 + Gamma U``.

    Args:
        A: state matrix ``(..., n, n)``.
        B: input matrix ``(..., n, m)``.
        C: output matrix ``(..., p, n)``; leading batch dimensions broadcast together.
        horizon: number of steps ``H`` (>= 1).

    Returns:
        ``Phi`` of shape ``(..., H * p, n)`` and ``Gamma`` of shape ``(..., H * p, H * m)``;
        block row ``i`` belongs to ``y_{i+1}``, block column ``j`` to ``u_j``.

    Raises:
        ValueError: inconsistent shapes or ``horizon < 1``.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be an integer >= 1. Got {horizon!r}.")
    n = A.shape[-1]
    if A.shape[-2] != n or B.shape[-2] != n or C.shape[-1] != n:
        raise ValueError(
            "A, B, C must have shapes (n, n), (n, m), (p, n). Got "
            f"{tuple(A.shape)}, {tuple(B.shape)}, {tuple(C.shape)}."
        )
    m, p = B.shape[-1], C.shape[-2]
    batch = torch.broadcast_shapes(A.shape[:-2], B.shape[:-2], C.shape[:-2])
    # C A^k for k = 0 .. H, built by repeated right-multiplication (H is small).
    CA = [C.expand(*batch, p, n)]
    for _ in range(horizon):
        CA.append(CA[-1] @ A)
    Phi = torch.cat(CA[1:], dim=-2)  # (..., H p, n)
    # Markov parameters C A^k B, k = 0 .. H-1; Gamma is block lower-triangular Toeplitz.
    markov = [ca @ B for ca in CA[:horizon]]  # each (..., p, m)
    zero = torch.zeros(*batch, p, m, dtype=markov[0].dtype, device=markov[0].device)
    rows = [
        torch.cat([markov[i - j] if j <= i else zero for j in range(horizon)], dim=-1)
        for i in range(horizon)
    ]
    Gamma = torch.cat(rows, dim=-2)  # (..., H p, H m)
    return Phi, Gamma


def simulate(A: torch.Tensor, B: torch.Tensor, C: torch.Tensor, x0: torch.Tensor,
             U: torch.Tensor) -> torch.Tensor:
    """Roll the model forward step by step (the reference the condensed form must match).

    Args:
        A, B, C: model matrices ``(n, n)``, ``(n, m)``, ``(p, n)`` (or with batch dims).
        x0: initial state ``(..., n)``.
        U: inputs ``(..., H, m)``.

    Returns:
        Outputs ``y_1 .. y_H`` of shape ``(..., H, p)``.
    """
    x = x0
    ys = []
    for i in range(U.shape[-2]):
        x = (A @ x.unsqueeze(-1)).squeeze(-1) + (B @ U[..., i, :].unsqueeze(-1)).squeeze(-1)
        ys.append((C @ x.unsqueeze(-1)).squeeze(-1))
    return torch.stack(ys, dim=-2)
