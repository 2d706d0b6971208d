"""The softened cooperative QP: output bounds relaxed by a slack ``s >= 0``.

Variables ``(U, s)``; rows ``Gamma U - s <= u`` and ``Gamma U + s >= l`` (``l, u`` already
shifted by the free response); cost ``QP(U) + w_1 sum(s) + w_2/2 ||s||^2``. The L1 term
makes the penalty exact: where ``w_1`` exceeds the output multipliers of a feasible problem
the optimum has ``s = 0`` and equals the hard-constrained one.
"""

from __future__ import annotations

import torch


def soft_problem(P: torch.Tensor, q: torch.Tensor, lb: torch.Tensor, ub: torch.Tensor,
                 G: torch.Tensor, l: torch.Tensor, u: torch.Tensor, w1: float, w2: float
                 ) -> tuple[torch.Tensor, ...]:
    """Softened problem in ``batch_qp`` form ``(P, q, lb, ub, G, l, u)``.

    Args:
        P: ``(k, nU, nU)``; q, lb, ub: ``(k, nU)``; G: ``(1 or k, r, nU)``; l, u: ``(k, r)``.
        w1, w2: L1 and quadratic slack weights.

    Returns:
        The same seven tensors for ``nU + r`` variables and ``2 r`` rows.
    """
    k, nU = q.shape
    r = G.shape[-2]
    dt = q.dtype
    P_s = torch.cat([
        torch.cat([P, torch.zeros(k, nU, r, dtype=dt)], -1),
        torch.cat([torch.zeros(k, r, nU, dtype=dt), (w2 * torch.eye(r, dtype=dt)).expand(k, r, r)],
                  -1),
    ], -2)
    q_s = torch.cat([q, torch.full((k, r), w1, dtype=dt)], -1)
    inf = torch.full((k, r), float("inf"), dtype=dt)
    lb_s = torch.cat([lb, torch.zeros(k, r, dtype=dt)], -1)
    ub_s = torch.cat([ub, inf], -1)
    eye = torch.eye(r, dtype=dt).expand(G.shape[0], r, r)
    G_s = torch.cat([torch.cat([G, -eye], -1), torch.cat([G, eye], -1)], -2)
    l_s = torch.cat([-inf, l], -1)
    u_s = torch.cat([u, inf], -1)
    return P_s, q_s, lb_s, ub_s, G_s, l_s, u_s
