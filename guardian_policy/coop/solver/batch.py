"""Batched dense QPs solved by ProxQP.

Problem form (one per batch element)::

    min_x  1/2 x' P x + q' x   s.t.  lb <= x <= ub,   l <= G x <= u

``solve_batch`` hands all problems to ``proxsuite.proxqp.dense.BatchQP`` and
``solve_in_parallel`` (one OpenMP pool, no Python loop around the solves; only the
per-problem ``init`` calls are a Python loop, because proxsuite has no vectorized init).
The certified active-set refinement and the implicit gradient live in
:mod:`~guardian_policy.coop.solver.active_set` and :mod:`~guardian_policy.coop.solver.core`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import proxsuite
import torch

# ProxQP treats bounds at or beyond this magnitude as absent.
PROXQP_INF = 1e20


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
