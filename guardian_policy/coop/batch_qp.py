"""Batched dense QPs: ProxQP solves them, an active-set KKT solve refines and differentiates.

Problem form (one per batch element)::

    min_x  1/2 x' P x + q' x   s.t.  lb <= x <= ub,   l <= G x <= u

``solve_batch`` hands all problems to ``proxsuite.proxqp.dense.BatchQP`` and
``solve_in_parallel`` (one OpenMP pool, no Python loop around the solves; only the
per-problem ``init`` calls are a Python loop, because proxsuite has no vectorized init).

``refine`` takes ProxQP's active set (the signs of its multipliers) and solves the
equality-constrained KKT system of that active set for the whole batch in torch::

    x_j = b_j                            for active bounds j   (b = lb or ub)
    (P x + q + G' lam)_j = 0             for free variables j
    G_i x = b_i                          for active rows i     (b = l or u)
    lam_i = 0                            for inactive rows i

This polishes the solution to machine precision and, because it is a differentiable torch
expression of ``P, q, G, lb, ub, l, u``, gives the implicit (OptNet) gradient of the QP
solution for a fixed active set through ordinary autograd. A tiny negative diagonal on the
active multipliers keeps the system nonsingular when active rows are linearly dependent.
The refined point is accepted only if it is primal feasible and the multipliers have the
right signs (a certificate of optimality); otherwise ProxQP's point is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import proxsuite
import torch

# ProxQP treats bounds at or beyond this magnitude as absent.
PROXQP_INF = 1e20
_KKT_REG = 1e-12


@dataclass(frozen=True)
class ProxQPSettings:
    """Settings handed to every ProxQP problem of a batch.

    Attributes:
        eps_abs: absolute tolerance on primal and dual residuals.
        max_iter: iteration cap (bounds the latency of infeasible problems).
        compute_preconditioner: Ruiz equilibration in ``init`` (costs about as much as a
            solve of these small problems; worth it for badly scaled ones).
        num_threads: OpenMP threads of ``solve_in_parallel``; ``None`` uses
            ``torch.get_num_threads()``.
        eps_infeasible: ProxQP's primal/dual infeasibility tolerance. Its default (1e-4)
            declares feasible problems with thin feasible sets infeasible; smaller values
            make such declarations trustworthy at the price of later detection.
    """

    eps_abs: float = 1e-9
    max_iter: int = 200
    compute_preconditioner: bool = False
    num_threads: int | None = None
    eps_infeasible: float = 1e-8


@dataclass
class BatchSolution:
    """ProxQP's answer for a batch: primal point, multipliers and status per problem."""

    x: np.ndarray  # (B, n)
    z_box: np.ndarray  # (B, n) multipliers of lb <= x <= ub (> 0: upper active)
    z_row: np.ndarray  # (B, r) multipliers of l <= G x <= u
    solved: np.ndarray  # (B,) bool, ProxQP reported PROXQP_SOLVED
    iterations: np.ndarray  # (B,) int


def _setup(qp, settings: ProxQPSettings) -> None:
    s = qp.settings
    s.eps_abs = settings.eps_abs
    s.eps_rel = 0.0
    s.max_iter = settings.max_iter
    s.verbose = False
    s.eps_primal_inf = settings.eps_infeasible
    s.eps_dual_inf = settings.eps_infeasible


def solve_batch(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
                settings: ProxQPSettings) -> BatchSolution:
    """Solve ``B`` dense QPs with ProxQP in parallel.

    Args:
        P: ``(B, n, n)`` float64 Hessians. ``q``: ``(B, n)``.
        lb, ub: ``(B, n)`` simple bounds (``+-PROXQP_INF`` for none).
        G: ``(1, r, n)`` (shared) or ``(B, r, n)`` constraint rows, or ``None``.
        l, u: ``(B, r)`` row bounds, or ``None`` with ``G``.
        settings: ProxQP settings.

    Returns:
        A ``BatchSolution``.
    """
    Bsz, n = q.shape
    r = 0 if G is None else G.shape[1]
    eye = np.eye(n)
    # The simple bounds go in as identity rows: BatchQP.init_qp_in_place has no box option.
    if G is None:
        Cmat = [eye]
        lo, hi = lb, ub
    else:
        Cmat = [np.ascontiguousarray(np.concatenate([eye, Gi], 0)) for Gi in G]
        lo, hi = np.concatenate([lb, l], 1), np.concatenate([ub, u], 1)
    shared = len(Cmat) == 1
    precond = settings.compute_preconditioner
    if Bsz == 1:
        qps = [proxsuite.proxqp.dense.QP(n, 0, n + r)]
        _setup(qps[0], settings)
        qps[0].init(P[0], q[0], None, None, Cmat[0], lo[0], hi[0], compute_preconditioner=precond)
        qps[0].solve()
    else:
        batch = proxsuite.proxqp.dense.BatchQP(Bsz)
        for i in range(Bsz):
            qp = batch.init_qp_in_place(n, 0, n + r)
            _setup(qp, settings)
            qp.init(P[i], q[i], None, None, Cmat[0] if shared else Cmat[i], lo[i], hi[i],
                    compute_preconditioner=precond)
        threads = settings.num_threads or torch.get_num_threads()
        proxsuite.proxqp.dense.solve_in_parallel(batch, num_threads=max(1, min(threads, Bsz)))
        qps = [batch.get(i) for i in range(Bsz)]
    res = [qp.results for qp in qps]
    x = np.stack([rs.x for rs in res])
    z = np.stack([rs.z for rs in res])
    solved_code = proxsuite.proxqp.PROXQP_SOLVED
    solved = np.array([rs.info.status == solved_code for rs in res], dtype=bool)
    iters = np.array([rs.info.iter for rs in res], dtype=np.int64)
    return BatchSolution(x=x, z_box=z[:, :n], z_row=z[:, n:], solved=solved, iterations=iters)


def _active_sign(z: torch.Tensor) -> torch.Tensor:
    # Multipliers below this are numerical noise of an eps_abs ~ 1e-9 solve.
    tol = 1e-8 * (1.0 + z.abs().amax(dim=-1, keepdim=True))
    return torch.where(z > tol, 1, torch.where(z < -tol, -1, 0))


def refine(P: torch.Tensor, q: torch.Tensor, lb: torch.Tensor, ub: torch.Tensor,
           G: torch.Tensor | None, l: torch.Tensor | None, u: torch.Tensor | None,
           sol: BatchSolution) -> tuple[torch.Tensor, torch.Tensor]:
    """Active-set KKT refinement of ProxQP's solution (differentiable).

    Args:
        P, q, lb, ub, G, l, u: the problems as float64 torch tensors (same shapes as for
            ``solve_batch``; gradients flow to all of them).
        sol: ProxQP's solution of the same problems.

    Returns:
        ``x`` ``(B, n)`` and ``ok`` ``(B,)`` bool (the refined point is certified optimal).
        Where ``ok`` is False the value is ProxQP's point and the gradient that of the
        refined system (straight-through).
    """
    Bsz, n = q.shape
    x_px = torch.as_tensor(sol.x, dtype=q.dtype)
    s_box = _active_sign(torch.as_tensor(sol.z_box, dtype=q.dtype))
    Db = s_box != 0  # (B, n)
    b_box = torch.where(s_box > 0, ub, torch.where(s_box < 0, lb, torch.zeros_like(lb)))
    F = (~Db).to(q.dtype)
    Dbf = Db.to(q.dtype)
    top_left = F.unsqueeze(-1) * P + torch.diag_embed(Dbf)
    rhs_x = torch.where(Db, b_box, -q)
    if G is None or G.shape[-2] == 0:
        M, rhs = top_left, rhs_x
        r = 0
    else:
        r = G.shape[-2]
        Gb = G.expand(Bsz, r, n)
        s_row = _active_sign(torch.as_tensor(sol.z_row, dtype=q.dtype))
        Do = s_row != 0
        Dof = Do.to(q.dtype)
        b_row = torch.where(s_row > 0, u, torch.where(s_row < 0, l, torch.zeros_like(l)))
        M = torch.cat([
            torch.cat([top_left, F.unsqueeze(-1) * Gb.transpose(-1, -2)], -1),
            torch.cat([Dof.unsqueeze(-1) * Gb, torch.diag_embed(1.0 - Dof - _KKT_REG * Dof)], -1),
        ], -2)
        rhs = torch.cat([rhs_x, torch.where(Do, b_row, torch.zeros_like(b_row))], -1)
    sol_kkt = torch.linalg.solve(M, rhs.unsqueeze(-1)).squeeze(-1)
    x = sol_kkt[:, :n]
    with torch.no_grad():
        ok = torch.isfinite(sol_kkt).all(-1)
        xd = x.detach()
        ptol_b = 1e-7 * (1.0 + torch.maximum(lb.abs(), ub.abs()).clamp(max=1e6))
        ok &= ((xd >= lb - ptol_b) & (xd <= ub + ptol_b)).all(-1)
        grad_lag = (P @ xd.unsqueeze(-1)).squeeze(-1) + q
        if r:
            lam = sol_kkt[:, n:].detach()
            gx = (Gb @ xd.unsqueeze(-1)).squeeze(-1)
            ptol_r = 1e-7 * (1.0 + torch.maximum(l.abs(), u.abs()).clamp(max=1e6))
            ok &= ((gx >= l - ptol_r) & (gx <= u + ptol_r)).all(-1)
            grad_lag = grad_lag + (Gb.transpose(-1, -2) @ lam.unsqueeze(-1)).squeeze(-1)
            dtol = 1e-7 * (1.0 + lam.abs().amax(-1, keepdim=True))
            ok &= ((s_row * lam) >= -dtol).all(-1)
        mu = -grad_lag  # multipliers of the active bounds
        dtol = 1e-7 * (1.0 + mu.abs().amax(-1, keepdim=True))
        ok &= ((s_box * mu) >= -dtol).all(-1)
        ok &= (grad_lag.abs() * F <= dtol).all(-1)
    x = torch.where(ok.unsqueeze(-1), x, x_px + (x - x.detach()).nan_to_num(0.0))
    return x, ok
