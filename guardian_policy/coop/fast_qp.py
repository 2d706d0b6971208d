"""Gradient-free fast path of ``CooperativeQP``: the QP built in numpy from cached pieces,
and a persistent, warm-started ProxQP problem for B = 1.

At B = 1 (the 50 ms control loop) torch's per-op overhead (15-35 us) dominated the old
layer. Here the parameter tensors (weights, bounds, model) are converted and condensed
once and cached on their identity and version counter (in-place edits bump the version),
so a control step only forms ``P`` (it depends on ``I``), ``q`` and the row bounds
(``x0``) in numpy, and updates one ``proxqp.dense.QP`` instead of re-creating it.
"""

from __future__ import annotations

import numpy as np
import proxsuite
import torch

from guardian_policy.coop import batch_qp
from guardian_policy.coop.batch_qp import BatchSolution, ProxQPSettings, _setup
from guardian_policy.coop.condensing import prediction_matrices

_CACHE_KEYS = ("Q_h", "Q_G", "u_min", "u_max", "A", "B", "C", "y_min", "y_max")


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy()


class NumpyProblem:
    """Builds the condensed hard QP in numpy; parameter-only pieces are cached.

    ``build(params, u_R, u_G, I, x0)`` takes the ``CooperativeQP._params`` dict (float64
    CPU tensors, leading dimension 1 or B) and numpy inputs ``u_R, u_G`` ``(B, H, m)``,
    ``I`` ``(B,)``, ``x0`` ``(B, n)`` or None, and returns ``(P, q, lb, ub, G, l, u)`` in
    ``batch_qp`` form (``G`` ``(1 or B, H p, H m)``, ``None`` without a model).
    """

    def __init__(self, horizon: int) -> None:
        self.horizon = horizon
        self._key: tuple | None = None
        self._p_ref: dict | None = None
        self._parts: dict[str, np.ndarray | None] = {}

    def _cached(self, p: dict[str, torch.Tensor]) -> dict[str, np.ndarray | None]:
        if p is self._p_ref:  # the layer's cached parameter dict: nothing changed
            return self._parts
        key = tuple((id(p[k]), p[k]._version) for k in _CACHE_KEYS if k in p)
        self._p_ref = p
        if key != self._key:
            H = self.horizon
            parts: dict[str, np.ndarray | None] = {
                "Q_h": _np(p["Q_h"]).copy(), "Q_G": _np(p["Q_G"]).copy(),
                "lb": np.tile(_np(p["u_min"]), (1, H)), "ub": np.tile(_np(p["u_max"]), (1, H)),
                "G": None, "Phi": None, "y_min": None, "y_max": None,
            }
            m = parts["Q_h"].shape[-1]
            h, i, j = np.meshgrid(np.arange(H), np.arange(m), np.arange(m), indexing="ij")
            parts["blk_dst"] = ((h * m + i) * (H * m) + h * m + j).reshape(-1)
            parts["blk_src"] = (i * m + j).reshape(-1)
            if "A" in p:
                with torch.no_grad():
                    Phi, Gamma = prediction_matrices(p["A"], p["B"], p["C"], H)
                parts |= {"Phi": _np(Phi).copy(), "G": np.ascontiguousarray(_np(Gamma)),
                          "y_min": np.tile(_np(p["y_min"]), (1, H)),
                          "y_max": np.tile(_np(p["y_max"]), (1, H))}
            self._key, self._parts = key, parts
        return self._parts

    def build(self, p: dict[str, torch.Tensor], u_R: np.ndarray, u_G: np.ndarray,
              I: np.ndarray, x0: np.ndarray | None) -> tuple[np.ndarray | None, ...]:
        c = self._cached(p)
        Bsz, H, m = u_R.shape
        nU = H * m
        Qh, QG = c["Q_h"], c["Q_G"]
        W = Qh + I[:, None, None] * QG  # (B, m, m)
        # block diagonal, one W per step: a gather/scatter with cached flat indices
        P = np.zeros((Bsz, nU * nU))
        P[:, c["blk_dst"]] = W.reshape(Bsz, m * m)[:, c["blk_src"]]
        P = P.reshape(Bsz, nU, nU)
        if Qh.shape[0] == 1 and QG.shape[0] == 1:  # shared weights: plain 2-D products
            q = -(u_R.reshape(-1, m) @ Qh[0].T).reshape(Bsz, nU)
            q -= I[:, None] * (u_G.reshape(-1, m) @ QG[0].T).reshape(Bsz, nU)
        else:
            q = -(u_R @ Qh.transpose(0, 2, 1)
                  + I[:, None, None] * (u_G @ QG.transpose(0, 2, 1))).reshape(Bsz, nU)
        lb, ub = c["lb"], c["ub"]
        if lb.shape[0] != Bsz:
            lb, ub = np.broadcast_to(lb, (Bsz, nU)), np.broadcast_to(ub, (Bsz, nU))
        if c["G"] is None:
            return P, q, lb, ub, None, None, None
        Phi = c["Phi"]
        f = x0 @ Phi[0].T if Phi.shape[0] == 1 else (Phi @ x0[..., None])[..., 0]
        return P, q, lb, ub, c["G"], c["y_min"] - f, c["y_max"] - f


class PersistentProxQP:
    """``batch_qp.solve_batch`` with one reused ``proxqp.dense.QP`` per shape at B = 1.

    The problem is updated in place (``QP.update``: no allocation, ~15% faster than a new
    ``QP`` + ``init``) and solved cold. Warm starts (``WARM_START_WITH_PREVIOUS_RESULT``)
    were measured on the closed-loop sequence of ``bench.qp``: 35% fewer iterations, but
    answers up to 2e-6 away from quadprog's (1e-2 when the penalties are reset in
    ``update``), against 2e-8 cold; the answer matters more than those iterations.
    Batches (B > 1) go to ``solve_batch``.
    """

    def __init__(self) -> None:
        self._qps: dict[tuple, tuple] = {}

    def __call__(self, P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                 G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
                 settings: ProxQPSettings) -> BatchSolution:
        if q.shape[0] != 1:
            return batch_qp.solve_batch(P, q, lb, ub, G, l, u, settings)
        n = q.shape[1]
        r = 0 if G is None else G.shape[-2]
        key = (n, r, settings)
        entry = self._qps.get(key)
        lo = lb[0] if G is None else np.concatenate([lb[0], l[0]])
        hi = ub[0] if G is None else np.concatenate([ub[0], u[0]])
        # the constraint matrix [I; G] is rebuilt only when G is another array with
        # other values (the layer's condensed G is cached, so usually the same object)
        if entry is not None and G is not entry[1] and not (
                G is not None and entry[1] is not None and np.array_equal(G, entry[1])):
            entry = None
        if entry is None:
            C = np.eye(n) if G is None else np.concatenate([np.eye(n), G[0]], 0)
            qp = proxsuite.proxqp.dense.QP(n, 0, n + r)
            _setup(qp, settings)
            qp.init(P[0], q[0], None, None, C, lo, hi,
                    compute_preconditioner=settings.compute_preconditioner)
            entry = [qp, G]
            self._qps[key] = entry
        else:
            entry[0].update(H=P[0], g=q[0], l=lo, u=hi)
        qp = entry[0]
        qp.solve()
        res = qp.results
        ok = res.info.status == proxsuite.proxqp.PROXQP_SOLVED
        z = res.z
        return BatchSolution(x=res.x[None].copy(), z_box=z[None, :n].copy(),
                             z_row=z[None, n:].copy(), solved=np.array([ok]),
                             iterations=np.array([res.info.iter], dtype=np.int64))
