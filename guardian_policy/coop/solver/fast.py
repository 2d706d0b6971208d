"""Gradient-free fast path of ``CooperativeQP``: the QP built in numpy from cached pieces,
and a persistent ProxQP problem for B = 1, updated in place and solved cold.

At B = 1 (the 50 ms control loop) torch's per-op overhead (15-35 us) dominated the old
layer. Here the parameter tensors (weights, bounds, model) are converted and condensed
once and cached on their identity and version counter (in-place edits bump the version),
so a control step only forms ``P`` (it depends on ``I``; reused while ``I`` repeats), ``q``
and the row bounds (``x0``) in numpy (``NumpyProblem.step``: a handful of small products
with cached maps), and updates one ``proxqp.dense.QP`` instead of re-creating it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import proxsuite
import torch

from guardian_policy.coop.solver import batch as batch_qp
from guardian_policy.coop.solver.active_set import block_entries
from guardian_policy.coop.solver.batch import PROXQP_INF, BatchSolution, ProxQPSettings, _setup
from guardian_policy.coop.solver.condensing import prediction_matrices
from guardian_policy.coop.solver.core import is_diagonal

_CACHE_KEYS = ("Q_h", "Q_G", "u_min", "u_max", "A", "B", "C", "y_min", "y_max")


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy()


def block_diagonal(W: np.ndarray, H: int) -> np.ndarray:
    """``(B, H m, H m)``: ``H`` copies of ``W`` ``(B, m, m)`` on the diagonal (the
    cooperative QP's Hessian, one block per step), by one scatter into zeros."""
    Bsz, m, _ = W.shape
    P = np.zeros((Bsz, H * m * H * m))
    P[:, block_entries(H * m, m)[0]] = np.tile(W.reshape(Bsz, m * m), H)
    return P.reshape(Bsz, H * m, H * m)


class NumpyProblem:
    """Builds the condensed hard QP in numpy; parameter-only pieces are cached.

    ``build(params, u_R, u_G, I, x0)`` takes the ``CooperativeQP._params`` dict (float64
    CPU tensors, leading dimension 1 or B) and numpy inputs ``u_R, u_G`` ``(B, H, m)``,
    ``I`` ``(B,)``, ``x0`` ``(B, n)`` or None, and returns ``(P, q, lb, ub, G, l, u)`` in
    ``solver.batch`` form (``G`` ``(1 or B, H p, H m)``, ``None`` without a model).
    """

    def __init__(self, horizon: int) -> None:
        self.horizon = horizon
        self._key: tuple | None = None
        self._p_ref: dict | None = None
        self._parts: dict[str, np.ndarray | None] = {}
        self._P1: tuple | None = None  # (I, parts, P) of the last B = 1 step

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
            Qh, QG = parts["Q_h"], parts["Q_G"]
            if ("A" not in p and Qh.shape[0] == 1 and QG.shape[0] == 1
                    and is_diagonal(Qh) and is_diagonal(QG)):
                # no model and diagonal shared weights: the B = 1 step is the closed form
                parts["diag"] = (np.tile(np.diagonal(Qh[0]), H), np.tile(np.diagonal(QG[0]), H))
            if "A" in p:
                with torch.no_grad():
                    Phi, Gamma = prediction_matrices(p["A"], p["B"], p["C"], H)
                parts |= {"Phi": _np(Phi).copy(), "G": np.ascontiguousarray(_np(Gamma)),
                          "y_min": np.tile(_np(p["y_min"]), (1, H)),
                          "y_max": np.tile(_np(p["y_max"]), (1, H))}
                # the B = 1 step: q's maps for held (1, m) and planned (1, H m) inputs,
                # the stacked bounds of [I; G] x and their shift by the free response
                Qh, QG, nU = parts["Q_h"][0], parts["Q_G"][0], H * m
                eye_H = np.eye(H)
                parts |= {
                    "shared": all(parts[k].shape[0] == 1 for k in (
                        "Q_h", "Q_G", "lb", "ub", "Phi", "G", "y_min", "y_max")),
                    "q_R": {2: -np.tile(Qh.T, (1, H)), 3: -np.kron(eye_H, Qh.T)},
                    "q_G": {2: -np.tile(QG.T, (1, H)), 3: -np.kron(eye_H, QG.T)},
                    "F": np.concatenate([np.zeros((nU, parts["Phi"].shape[-1])),
                                         parts["Phi"][0]]),
                    "lo1": np.concatenate([parts["lb"][0], parts["y_min"][0]]),
                    "hi1": np.concatenate([parts["ub"][0], parts["y_max"][0]]),
                }
                parts["inf_rows"] = not (np.isfinite(parts["lo1"]).all()
                                         and np.isfinite(parts["hi1"]).all())
            self._key, self._parts = key, parts
        return self._parts

    def build(self, p: dict[str, torch.Tensor], u_R: np.ndarray, u_G: np.ndarray,
              I: np.ndarray, x0: np.ndarray | None) -> tuple[np.ndarray | None, ...]:
        c = self._cached(p)
        Bsz, H, m = u_R.shape
        nU = H * m
        Qh, QG = c["Q_h"], c["Q_G"]
        W = Qh + I[:, None, None] * QG  # (B, m, m)
        P = block_diagonal(W, H)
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

    def closed_form_step(self, p: dict[str, torch.Tensor], u_R: np.ndarray, u_G: np.ndarray,
                         I: float) -> np.ndarray | None:
        """The B = 1 plan ``(H m,)`` of a layer without a model and with diagonal shared
        weights, or None otherwise. The QP then splits into 1-D parabolas on intervals
        (``solve_core``'s closed form): each ``x_j`` is its vertex ``-q_j / P_jj`` clamped
        to ``[lb_j, ub_j]``. ``q`` and ``diag(P)`` are formed by the same float operations
        as :meth:`build` and ``solve_core`` form them, so the plan equals theirs bit for bit.
        ``u_R``, ``u_G``: ``(1, m)`` or ``(1, H, m)``; ``I`` a number."""
        c = self._cached(p)
        diag = c.get("diag")
        if diag is None:
            return None
        H, m = self.horizon, c["Q_h"].shape[-1]
        # the general path's (B H, m) products of the inputs held over the horizon
        held = [np.broadcast_to(u.reshape(1, -1, m), (1, H, m)).reshape(-1, m) for u in (u_R, u_G)]
        q = -(held[0] @ c["Q_h"][0].T).reshape(1, H * m)
        q -= I * (held[1] @ c["Q_G"][0].T).reshape(1, H * m)
        d = diag[0] + I * diag[1]
        return np.clip(-q[0] / d, c["lb"][0], c["ub"][0])

    def step(self, p: dict[str, torch.Tensor], u_R: np.ndarray, u_G: np.ndarray, I: float,
             x0: np.ndarray) -> StepProblem | None:
        """The B = 1 problem with a model in ProxQP's form, or None where a parameter is
        per-batch (the general path then checks it). ``u_R``, ``u_G``: ``(1, m)`` or
        ``(1, H, m)``; ``I`` a number; ``x0`` ``(1, n)``."""
        c = self._cached(p)
        if not c.get("shared"):
            return None
        if self._P1 is None or self._P1[0] != I or self._P1[1] is not c:
            # P depends on I only: a hard switch reuses it between steps
            self._P1 = (I, c, block_diagonal(c["Q_h"] + I * c["Q_G"], self.horizon)[0])
        # q = -(Q_h u_R,i + I Q_G u_G,i) stacked: one product per input, held inputs
        # (1, m) through a matrix that repeats them over the horizon
        q = u_R.reshape(1, -1) @ c["q_R"][u_R.ndim]
        q += I * (u_G.reshape(1, -1) @ c["q_G"][u_G.ndim])
        shift = c["F"] @ x0[0]  # (0 on the box rows, Phi x0 on the output rows)
        lo, hi = c["lo1"] - shift, c["hi1"] - shift
        if c["inf_rows"]:  # ProxQP wants absent bounds as +-PROXQP_INF
            return StepProblem(self._P1[2], q[0], np.maximum(lo, -PROXQP_INF),
                               np.minimum(hi, PROXQP_INF), lo, hi, c)
        return StepProblem(self._P1[2], q[0], lo, hi, lo, hi, c)


class StepProblem(NamedTuple):
    """One B = 1 problem in ProxQP's form: ``P`` ``(n, n)``, ``q`` ``(n,)`` and the bounds
    ``lo``, ``hi`` ``(n + r,)`` of ``[I; G] x`` (``+-PROXQP_INF`` for none); ``lo_raw``,
    ``hi_raw`` the same with ``+-inf`` kept, and ``parts`` the cached pieces (``lb``,
    ``ub`` ``(1, n)``, ``G`` ``(1, r, n)``)."""

    P: np.ndarray
    q: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lo_raw: np.ndarray
    hi_raw: np.ndarray
    parts: dict

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The same problem in ``solver.batch`` form ``(P, q, lb, ub, G, l, u)``, B = 1."""
        c, n = self.parts, self.q.shape[0]
        return (self.P[None], self.q[None], c["lb"], c["ub"], c["G"], self.lo_raw[None, n:],
                self.hi_raw[None, n:])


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
        self._qps: dict[tuple, list] = {}
        self._last: tuple | None = None  # (settings, G, n, entry) of the last solve
        self._solved: tuple | None = None  # (P, q, lo, hi) of the last solve

    def solve_one(self, P: np.ndarray, q: np.ndarray, G: np.ndarray | None, lo: np.ndarray,
                  hi: np.ndarray, settings: ProxQPSettings) -> proxsuite.proxqp.Results:
        """Solve one problem ``P`` ``(n, n)``, ``q`` ``(n,)``, ``lo <= [I; G[0]] x <= hi``
        (``lo``, ``hi`` ``(n + r,)``) on the persistent ``QP``; returns its results."""
        last = self._last  # the control loop: the same settings and G as the last step
        if last is not None and last[0] is settings and last[1] is G and last[2] == q.shape[0]:
            entry = last[3]
            entry[0].update(H=P, g=q, l=lo, u=hi)
            entry[0].solve()
            self._solved = (P, q, lo, hi)
            return entry[0].results
        n = q.shape[0]
        r = 0 if G is None else G.shape[-2]
        key = (n, r, settings)
        entry = self._qps.get(key)
        # the constraint matrix [I; G] is rebuilt only when G is another array with
        # other values (the layer's condensed G is cached, so usually the same object)
        if entry is not None and G is not entry[1] and not (
                G is not None and entry[1] is not None and np.array_equal(G, entry[1])):
            entry = None
        if entry is None:
            C = np.eye(n) if G is None else np.concatenate([np.eye(n), G[0]], 0)
            qp = proxsuite.proxqp.dense.QP(n, 0, n + r)
            _setup(qp, settings)
            qp.init(P, q, None, None, C, lo, hi,
                    compute_preconditioner=settings.compute_preconditioner)
            entry = [qp, G]
            self._qps[key] = entry
        else:
            entry[0].update(H=P, g=q, l=lo, u=hi)
        self._last = (settings, G, n, entry)  # holds G and settings: their ids stay theirs
        entry[0].solve()
        self._solved = (P, q, lo, hi)
        return entry[0].results

    def _just_solved(self, P: np.ndarray, q: np.ndarray, G: np.ndarray | None,
                     lo: np.ndarray, hi: np.ndarray, settings: ProxQPSettings
                     ) -> proxsuite.proxqp.Results | None:
        """The results of the last solve if it was this very problem (a step whose hard
        problem was not solved hands the same arrays to ``solve_core``), else None."""
        last, solved = self._last, self._solved
        if last is None or solved is None or last[0] is not settings or last[1] is not G:
            return None
        if all(np.array_equal(a, b) for a, b in zip(solved, (P, q, lo, hi), strict=True)):
            return last[3][0].results
        return None

    def __call__(self, P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                 G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
                 settings: ProxQPSettings) -> BatchSolution:
        if q.shape[0] != 1:
            return batch_qp.solve_batch(P, q, lb, ub, G, l, u, settings)
        n = q.shape[1]
        lo = lb[0] if G is None else np.concatenate([lb[0], l[0]])
        hi = ub[0] if G is None else np.concatenate([ub[0], u[0]])
        res = self._just_solved(P[0], q[0], G, lo, hi, settings)
        if res is None:
            res = self.solve_one(P[0], q[0], G, lo, hi, settings)
        ok = res.info.status == proxsuite.proxqp.PROXQP_SOLVED
        z = res.z
        return BatchSolution(x=res.x[None].copy(), z_box=z[None, :n].copy(),
                             z_row=z[None, n:].copy(), solved=np.array([ok]),
                             iterations=np.array([res.info.iter], dtype=np.int64))
