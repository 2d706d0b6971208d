"""The numpy core of ``CooperativeQP``: which solver answers which batch element, and the
differentiable wrapper around it.

``solve_core`` takes a batch of problems in ``solver.batch`` form (float64 numpy) and answers
each element by the first of these paths that applies (``PATH_*`` codes, ``QPStatus.path``):

0. ``PATH_CLOSED_FORM`` (exact, no solver): no output rows and a diagonal Hessian. Then
   the objective is ``sum_j 1/2 P_jj x_j^2 + q_j x_j`` and the box constrains each ``x_j``
   alone, so the QP splits into 1-D problems; a convex parabola on an interval is minimized
   at its vertex ``-q_j / P_jj`` clamped to the interval. (The cooperative QP without a
   model and with diagonal ``Q_h``, ``Q_G``; any ``I``.)
1. ``PATH_ACTIVE_SET`` (batched shortcut, only when ``shortcut``): an ADMM-seeded
   active-set iteration (``active_set``) proposes an active set, its KKT system is solved
   and the point is kept only if it passes the KKT certificate (feasible, right multiplier
   signs, stationary), which proves it is the optimum of the convex QP.
2. ``PATH_PROXQP``: ProxQP (``BatchQP`` + ``solve_in_parallel``, or a persistent ``QP``
   at B = 1) on the hard problem, for everything the shortcut did not certify.
3. ``PATH_PROXQP_SOFT``: ProxQP on the softened problem (``solver.soft``) where the hard one
   was not solved (infeasible output bounds, iteration cap).
4. ``PATH_FALLBACK``: non-finite answers: the box-free optimum clamped on the box.

With ``polish``, ProxQP's answers are polished on their active set (multiplier signs) and
kept polished where that point certifies (``refined``). Every answer is finally clamped on
the box. ``CoreResult.groups`` records each element's active set and the factorization
of its KKT system, which is what ``QPSolutionFn`` differentiates (the implicit gradient of
the QP for a fixed active set; the backward pass only forms new right-hand sides).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from guardian_policy.coop.solver import batch as batch_qp
from guardian_policy.coop.solver.active_set import (
    KKTFactor,
    KKTPoint,
    active_signs,
    admm_signs,
    block_size,
    certify,
    kkt_adjoint,
    kkt_factor,
    kkt_point,
    solve_active_set,
)
from guardian_policy.coop.solver.batch import PROXQP_INF, BatchSolution, ProxQPSettings
from guardian_policy.coop.solver.soft import hard_gradients, soft_problem

PATH_CLOSED_FORM, PATH_ACTIVE_SET, PATH_PROXQP, PATH_PROXQP_SOFT, PATH_FALLBACK = range(5)
PATH_NAMES = ("closed_form", "active_set", "proxqp", "proxqp_soft", "fallback")

Arrays = tuple[np.ndarray | None, ...]  # (P, q, lb, ub, G, l, u)
HardSolver = Callable[..., BatchSolution]


@dataclass
class Group:
    """Elements ``idx`` answered on one active set of one problem form (for backward)."""

    idx: np.ndarray
    soft: bool
    P: np.ndarray
    G: np.ndarray | None
    s_box: np.ndarray
    s_row: np.ndarray | None
    point: KKTPoint
    block: int = 0  # block size of P (active_set.block_size), 0: dense
    factor: KKTFactor | None = None  # the forward's factorization, reused by the adjoint

    def keep(self, sel: np.ndarray) -> None:
        """Restrict the group to its members ``sel`` (a boolean mask over ``idx``)."""
        self.idx, self.P, self.s_box = self.idx[sel], self.P[sel], self.s_box[sel]
        self.G = self.G if self.G is None or self.G.shape[0] == 1 else self.G[sel]
        self.s_row = None if self.s_row is None else self.s_row[sel]
        self.point = KKTPoint(*(a[sel] for a in self.point))
        self.factor = None if self.factor is None else self.factor.take(sel)


@dataclass
class CoreResult:
    """``x`` ``(B, n)`` (clamped on the box) and per-element status arrays ``(B,)``."""

    x: np.ndarray
    path: np.ndarray
    solved: np.ndarray
    refined: np.ndarray
    clamped: np.ndarray
    iterations: np.ndarray
    groups: list[Group] = field(default_factory=list)


def is_diagonal(P: np.ndarray) -> bool:
    """Whether every ``(n, n)`` matrix of the batch ``P`` ``(B, n, n)`` is diagonal."""
    off = P.copy()
    off[:, np.arange(P.shape[-1]), np.arange(P.shape[-1])] = 0.0
    return not off.any()


def _take(prob: Arrays, idx: np.ndarray) -> Arrays:
    """Sub-batch ``idx`` (a shared ``(1, r, n)`` G stays shared)."""
    return tuple(None if a is None else a if (k == 4 and a.shape[0] == 1) else a[idx]
                 for k, a in enumerate(prob))


def _solve_set(prob: Arrays, s_box: np.ndarray, s_row: np.ndarray | None,
               block: int) -> tuple[KKTPoint, KKTFactor]:
    """KKT point of the active set ``(s_box, s_row)`` of ``prob``, and its factorization."""
    fac = kkt_factor(prob[0], prob[4], s_box, s_row, block)
    return kkt_point(fac, *prob, s_box, s_row), fac


def _proxqp(prob: Arrays, settings: ProxQPSettings, polish: bool, solver: HardSolver,
            block: int = 0) -> tuple[np.ndarray, BatchSolution, np.ndarray,
                                     np.ndarray | None, np.ndarray | None, KKTPoint | None,
                                     KKTFactor | None]:
    """ProxQP on ``prob``; returns ``x``, the solution, ``refined`` and the active set
    (its KKT point and factorization only with ``polish``)."""
    # only the row bounds can be infinite (u_min/u_max are finite, the soft slack's ub is
    # handled by ProxQP's own infinity); ProxQP wants them as +-PROXQP_INF
    P, q, lb, ub, G, l, u = prob
    if G is not None:
        l, u = np.maximum(l, -PROXQP_INF), np.minimum(u, PROXQP_INF)
    sol = solver(P, q, lb, np.minimum(ub, PROXQP_INF), G, l, u, settings)
    if not polish:
        return sol.x, sol, np.zeros(len(sol.x), bool), None, None, None, None
    s_box = active_signs(sol.z_box)
    s_row = active_signs(sol.z_row) if prob[4] is not None else None
    pt, fac = _solve_set(prob, s_box, s_row, block)
    ok = certify(*prob, s_box, s_row, pt, tol=1e-7)
    return np.where(ok[:, None], pt.x, sol.x), sol, ok, s_box, s_row, pt, fac


def solve_core(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
               G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None, *,
               hard: ProxQPSettings, soft: ProxQPSettings, w1: float, w2: float,
               polish: bool, shortcut: bool, closed_form: bool = True,
               solver: HardSolver | None = None, block: int = 0) -> CoreResult:
    """Answer a batch of QPs by the paths of the module docstring.

    Args:
        P: ``(B, n, n)``; q, lb, ub: ``(B, n)``; G: ``(1 or B, r, n)`` or None;
            l, u: ``(B, r)`` or None (``+-inf``: no bound). All float64.
        hard, soft: ProxQP settings of the hard and the softened problem.
        w1, w2: slack weights of the softened problem.
        polish: polish ProxQP's answers on their active set (machine precision) and record
            every element's active set in ``groups`` (what the gradient needs).
        shortcut: try the certified active-set path before ProxQP.
        closed_form: use the exact closed form where it applies.
        block: block size of the block-diagonal Hessians (``m`` for the cooperative QP;
            checked here, ignored where it does not hold), 0 for dense.
        solver: ProxQP driver with ``batch_qp.solve_batch``'s signature (default: that).

    Returns:
        A ``CoreResult``.
    """
    solver = solver or batch_qp.solve_batch
    prob = (P, q, lb, ub, G, l, u)
    Bsz, n = q.shape
    r = 0 if G is None else G.shape[-2]
    x = np.zeros((Bsz, n))
    path = np.full(Bsz, PATH_PROXQP, np.int8)
    solved = np.zeros(Bsz, bool)
    refined = np.zeros(Bsz, bool)
    iters = np.zeros(Bsz, np.int64)
    groups: list[Group] = []
    todo = np.arange(Bsz)
    block = block_size(P, block) if (polish or shortcut) else 0
    if closed_form and r == 0 and is_diagonal(P):
        d = np.einsum("bii->bi", P)
        x_cf = -q / d
        x = np.clip(x_cf, lb, ub)
        s_box = np.where(x_cf > ub, 1, np.where(x_cf < lb, -1, 0)).astype(np.int8)
        path[:], solved[:], refined[:] = PATH_CLOSED_FORM, True, True
        if polish:
            pt, fac = _solve_set(prob, s_box, None, block)
            groups.append(Group(todo, False, P, None, s_box, None, pt, block, fac))
        todo = todo[:0]
    elif shortcut:
        s_box, s_row = admm_signs(*prob)
        res = solve_active_set(*prob, max_iter=4, s_box0=s_box, s_row0=s_row, block=block)
        ok = np.flatnonzero(res.ok)
        x[ok] = res.point.x[ok]
        path[ok], solved[ok], refined[ok] = PATH_ACTIVE_SET, True, True
        # one group per factorization the iteration stopped on (each is reused backward)
        for d, fac in res.factors:
            sel = res.ok[d]
            if sel.any():
                k = d[sel]
                groups.append(Group(k, False, P[k], G if G is None or G.shape[0] == 1 else G[k],
                                    res.s_box[k], res.s_row[k] if r else None,
                                    KKTPoint(*(a[k] for a in res.point)), block, fac.take(sel)))
        todo = np.flatnonzero(~res.ok)
    if todo.size:
        sub = prob if todo.size == Bsz else _take(prob, todo)
        x_h, sol, ok, s_box, s_row, pt, fac = _proxqp(sub, hard, polish, solver, block)
        need_soft = ~sol.solved if r else np.zeros(len(todo), bool)
        keep = ~need_soft
        k = todo[keep]
        x[k], solved[k], refined[k] = x_h[keep], sol.solved[keep] | ok[keep], ok[keep]
        iters[todo] = sol.iterations
        if polish:
            G_k = None if r == 0 else sub[4] if sub[4].shape[0] == 1 else sub[4][keep]
            groups.append(Group(k, False, sub[0][keep], G_k, s_box[keep],
                                None if s_row is None else s_row[keep],
                                KKTPoint(*(a[keep] for a in pt)), block, fac.take(keep)))
        if need_soft.any():
            js = todo[need_soft]
            sp = soft_problem(*_take(prob, js), w1, w2)
            b_s = block_size(sp[0], block) if block else 0
            x_s, sol_s, ok_s, sb_s, sr_s, pt_s, fac_s = _proxqp(sp, soft, polish, solver, b_s)
            x[js], solved[js], refined[js] = x_s[:, :n], sol_s.solved | ok_s, ok_s
            path[js] = PATH_PROXQP_SOFT
            iters[js] += sol_s.iterations
            if polish:
                groups.append(Group(js, True, sp[0], sp[4], sb_s, sr_s, pt_s, b_s, fac_s))
    bad = ~np.isfinite(x).all(-1)
    if bad.any():
        # never NaN: the box-free optimum, then the box (its gradient: that of the clamp)
        jb = np.flatnonzero(bad)
        with np.errstate(all="ignore"):
            x_cf = np.linalg.solve(P[jb], -q[jb, :, None])[..., 0]
        x_cf = np.nan_to_num(x_cf, nan=0.0, posinf=0.0, neginf=0.0)
        x[jb] = np.clip(x_cf, lb[jb], ub[jb])
        path[jb], solved[jb], refined[jb] = PATH_FALLBACK, False, False
        s_box = np.where(x_cf > ub[jb], 1, np.where(x_cf < lb[jb], -1, 0)).astype(np.int8)
        for g in groups:  # the fallback answer replaces the failed one's gradient
            keep = ~np.isin(g.idx, jb)
            if not keep.all():
                g.keep(keep)
        if polish:
            pt, fac = _solve_set((P[jb], q[jb], lb[jb], ub[jb], None, None, None), s_box, None, 0)
            groups.append(Group(jb, False, P[jb], None, s_box, None, pt, 0, fac))
    x_box = np.clip(x, lb, ub)
    clamped = (np.abs(x_box - x) > 1e-9).any(-1)
    return CoreResult(x_box, path, solved, refined, clamped, iters, groups)


class QPSolutionFn(torch.autograd.Function):
    """``x(P, q, lb, ub, G, l, u)`` solved by ``solve_core``; backward is the implicit
    gradient of each element's active set (``active_set.kkt_adjoint``), value and gradient
    straight-through where an answer is not certified (as ProxQP's point is then kept)."""

    @staticmethod
    def forward(ctx, P, q, lb, ub, G, l, u, kwargs: dict, out: dict):  # noqa: ANN001, ANN205
        arrays = [None if t is None else t.detach().numpy() for t in (P, q, lb, ub, G, l, u)]
        res = solve_core(*arrays, **kwargs)
        out["result"] = res
        ctx.res, ctx.n = res, q.shape[1]
        ctx.G_shape = None if G is None else G.shape
        return torch.from_numpy(res.x)

    @staticmethod
    def backward(ctx, gx):  # noqa: ANN001, ANN205
        res, n = ctx.res, ctx.n
        Bsz = gx.shape[0]
        gx = gx.detach().numpy()
        names = ("P", "q", "lb", "ub", "G", "l", "u")
        # only what autograd asks for: the outer products of dP and dG cost most
        want = frozenset(k for k, need in zip(names, ctx.needs_input_grad, strict=False) if need)
        shapes = {"P": (Bsz, n, n), "q": (Bsz, n), "lb": (Bsz, n), "ub": (Bsz, n)}
        if ctx.G_shape is not None:
            r = ctx.G_shape[1]
            shapes |= {"G": (Bsz, r, n), "l": (Bsz, r), "u": (Bsz, r)}
        acc = {k: np.zeros(shp) for k, shp in shapes.items() if k in want}
        for g in res.groups:
            if not g.idx.size:
                continue
            g_in = gx[g.idx]
            if g.soft:
                g_in = np.concatenate([g_in, np.zeros((len(g.idx), g.P.shape[1] - n))], -1)
            grads = kkt_adjoint(g.P, g.G, g.s_box, g.s_row, g.point, g_in, g.block,
                                factor=g.factor, want=want)
            if g.soft:
                grads = hard_gradients(grads, n, ctx.G_shape[1])
            for k, v in grads.items():
                if v is not None and k in acc:
                    acc[k][g.idx] += v
        if "G" in acc and ctx.G_shape[0] == 1:
            acc["G"] = acc["G"].sum(0, keepdims=True)
        outs = [acc.get(k) for k in names]
        return (*(None if o is None else torch.from_numpy(o) for o in outs), None, None)
