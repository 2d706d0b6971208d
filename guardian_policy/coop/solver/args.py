"""Argument normalization for ``CooperativeQP``: weights, bounds and model matrices.

Each helper accepts what users naturally pass (a number, a per-channel vector, a full
matrix, or a per-batch stack), checks it through ``guardian_policy.utils.checks`` and
returns one canonical shape with a leading batch dimension of 1 (shared) or ``B``.
"""

from __future__ import annotations

import torch

from guardian_policy.utils.checks import check_tensor

_WORK = torch.float64


def as_tensor(name: str, value: object, *, allow_inf: bool = False) -> torch.Tensor:
    """A float64 CPU tensor from a tensor or a number (gradients are kept)."""
    if isinstance(value, bool):
        raise TypeError(f"{name} must be a number or a torch.Tensor. Got bool.")
    if isinstance(value, int | float):
        value = torch.tensor(float(value), dtype=_WORK)
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must be a number or a torch.Tensor. Got {type(value).__name__}.")
    check_tensor(name, value, finite=not allow_inf, nonempty=True)
    if allow_inf and bool(torch.isnan(value).any()):
        raise ValueError(f"{name} must not contain NaN (use +-inf for an absent bound).")
    return value.to(device="cpu", dtype=_WORK)


def weight_matrix(name: str, value: object, m: int | None, *, definite: bool) -> torch.Tensor:
    """``Q`` as ``(Bq, m, m)``: from a number (``q I``), ``(m,)`` (diagonal), ``(m, m)`` or
    ``(B, m, m)``. Checks symmetry and positive (semi)definiteness.

    Args:
        name: argument name for messages (``"Q_h"``).
        value: the weight.
        m: input dimension when already known.
        definite: require positive definite (``Q_h``) instead of semidefinite (``Q_G``).
    """
    Q = as_tensor(name, value)
    if Q.ndim == 0:
        if m is None:
            raise ValueError(f"{name} must be a vector or matrix when m is not known. Got a number.")
        Q = Q * torch.eye(m, dtype=_WORK)
    elif Q.ndim == 1:
        Q = torch.diag_embed(Q)
    if Q.ndim == 2:
        Q = Q.unsqueeze(0)
    if Q.ndim != 3 or Q.shape[-1] != Q.shape[-2]:
        raise ValueError(
            f"{name} must be a number, (m,), (m, m) or (B, m, m). Got shape {tuple(Q.shape)}."
        )
    if m is not None and Q.shape[-1] != m:
        raise ValueError(f"{name} must have m = {m} columns. Got shape {tuple(Q.shape)}.")
    Qd = Q.detach()
    if not torch.allclose(Qd, Qd.transpose(-1, -2), rtol=1e-10, atol=1e-12):
        raise ValueError(f"{name} must be symmetric. Got an asymmetric matrix.")
    low = torch.linalg.eigvalsh(Qd).amin()
    scale = 1e-12 * max(1.0, float(Qd.abs().amax()))
    if definite and low <= scale:
        raise ValueError(f"{name} must be positive definite. Got smallest eigenvalue {float(low):.3g}.")
    if not definite and low < -scale:
        raise ValueError(
            f"{name} must be positive semidefinite. Got smallest eigenvalue {float(low):.3g}."
        )
    return Q


def bound_vector(name: str, value: object, dim: int, *, allow_inf: bool) -> torch.Tensor:
    """A bound as ``(Bb, dim)``: from a number, ``(dim,)`` or ``(B, dim)``."""
    v = as_tensor(name, value, allow_inf=allow_inf)
    if v.ndim == 0:
        v = v.expand(dim)
    if v.ndim == 1:
        v = v.unsqueeze(0)
    if v.ndim != 2 or v.shape[-1] != dim:
        raise ValueError(
            f"{name} must be a number, ({dim},) or (B, {dim}). Got shape {tuple(v.shape)}."
        )
    return v


def model_matrix(name: str, value: object, rows: int | None, cols: int | None) -> torch.Tensor:
    """A model matrix as ``(Bm, rows, cols)`` from ``(rows, cols)`` or ``(B, rows, cols)``."""
    M = as_tensor(name, value)
    if M.ndim == 2:
        M = M.unsqueeze(0)
    if M.ndim != 3 or (rows is not None and M.shape[-2] != rows) or (
        cols is not None and M.shape[-1] != cols
    ):
        want = f"({rows if rows is not None else 'r'}, {cols if cols is not None else 'c'})"
        raise ValueError(f"{name} must have shape {want} or (B, *{want}). Got {tuple(M.shape)}.")
    return M


def batch_of(name: str, t: torch.Tensor, B: int) -> None:
    """Check that a per-batch leading dimension is 1 or ``B``."""
    if t.shape[0] not in (1, B):
        raise ValueError(
            f"{name} must be shared or have batch size {B}. Got leading size {t.shape[0]}."
        )


def plain(t: object, ndims: tuple[int, ...], last: int | None) -> bool:
    """Cheap pre-check (``check_tensor`` costs ~10 us): a nonempty floating tensor of an
    accepted rank and last size."""
    return (isinstance(t, torch.Tensor) and t.dim() in ndims and t.is_floating_point()
            and t.numel() > 0 and (last is None or t.shape[-1] == last))
