"""The softened cooperative QP: output bounds relaxed by a slack ``s >= 0``.

Variables ``(U, s)``; rows ``Gamma U - s <= u`` and ``Gamma U + s >= l`` (``l, u`` already
shifted by the free response); cost ``QP(U) + w_1 sum(s) + w_2/2 ||s||^2``. The L1 term
makes the penalty exact: where ``w_1`` exceeds the output multipliers of a feasible problem
the optimum has ``s = 0`` and equals the hard-constrained one.
"""

from __future__ import annotations

import numpy as np


def soft_problem(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                 G: np.ndarray, l: np.ndarray, u: np.ndarray, w1: float, w2: float
                 ) -> tuple[np.ndarray, ...]:
    """Softened problem in ``solver.batch`` form ``(P, q, lb, ub, G, l, u)`` (float64 numpy).

    Args:
        P: ``(k, nU, nU)``; q, lb, ub: ``(k, nU)``; G: ``(1 or k, r, nU)``; l, u: ``(k, r)``.
        w1, w2: L1 and quadratic slack weights.

    Returns:
        The same seven arrays for ``nU + r`` variables and ``2 r`` rows.
    """
    k, nU = q.shape
    r = G.shape[-2]
    P_s = np.zeros((k, nU + r, nU + r))
    P_s[:, :nU, :nU] = P
    P_s[:, np.arange(nU, nU + r), np.arange(nU, nU + r)] = w2
    q_s = np.concatenate([q, np.full((k, r), w1)], -1)
    inf = np.full((k, r), np.inf)
    lb_s = np.concatenate([lb, np.zeros((k, r))], -1)
    ub_s = np.concatenate([ub, inf], -1)
    eye = np.broadcast_to(np.eye(r), (G.shape[0], r, r))
    G_s = np.concatenate([np.concatenate([G, -eye], -1), np.concatenate([G, eye], -1)], -2)
    l_s = np.concatenate([-inf, l], -1)
    u_s = np.concatenate([u, inf], -1)
    return P_s, q_s, lb_s, ub_s, G_s, l_s, u_s


def hard_gradients(grads: dict[str, np.ndarray | None], nU: int, r: int
                   ) -> dict[str, np.ndarray | None]:
    """Map gradients with respect to the soft problem's arrays back to the hard problem's.

    The soft arrays embed the hard ones (``P`` top-left block, ``q``/``lb``/``ub`` first
    ``nU`` entries, ``G`` in both row blocks, ``u`` in the first and ``l`` in the second row
    block); the other entries are constants, so their gradients are dropped. Entries that
    are None (not asked for) stay None.
    """
    def cut(k: str, *idx: slice) -> np.ndarray | None:
        v = grads.get(k)
        return None if v is None else v[(slice(None), *idx)]

    G = grads.get("G")
    return {
        "P": cut("P", slice(nU), slice(nU)), "q": cut("q", slice(nU)),
        "lb": cut("lb", slice(nU)), "ub": cut("ub", slice(nU)),
        "G": None if G is None else G[:, :r, :nU] + G[:, r:, :nU],
        "l": cut("l", slice(r, None)), "u": cut("u", slice(r)),
    }
