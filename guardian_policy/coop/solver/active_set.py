"""Batched active-set KKT solves of small dense QPs in numpy, with an optimality certificate.

Problem form (one per batch element, as in ``solver.batch``)::

    min_x  1/2 x' P x + q' x   s.t.  lb <= x <= ub,   l <= G x <= u

An active set is a sign per bound, ``s_box`` ``(B, n)`` and ``s_row`` ``(B, r)`` in
``{-1, 0, +1}`` (lower active, inactive, upper active). ``kkt_solve`` solves the equality
QP of a given active set for the whole batch: the active bounds fix their variables, the
remaining (free) variables and the multipliers ``lam`` of the active rows follow from the
Schur complement ``S = G_F P_FF^-1 G_F'``, formed over the active rows only (compacted
into as many slots as the element with the most of them has, usually one or two), so
the batched solves are ``k x k`` instead of one ``(n + r)``-sized KKT solve. A tiny ridge on
``S`` keeps it nonsingular when active rows are linearly dependent. ``kkt_factor`` does
the part that depends on the active set only (``KKTFactor``), ``kkt_point`` the part that
depends on ``q`` and the bounds, so the adjoint reuses the forward's factorization.

``certify`` is the KKT test that makes a candidate trustworthy: primal feasibility of all
bounds and rows, right signs of all multipliers, stationarity on the free variables. A point
that passes is the optimum of the convex QP (KKT conditions are sufficient), whatever
produced its active set.

``solve_active_set`` is a primal-dual active-set iteration (Hintermueller, Ito, Kunisch,
SIAM J. Optim. 2002, "semismooth Newton"): from the unconstrained optimum, predict the
active set from ``multiplier + c * (constraint - bound)``, solve its KKT system, repeat until
the prediction repeats, then certify. It usually needs 2-4 steps on these MPC problems but
is not guaranteed to converge (it can cycle); elements that do not certify within
``max_iter`` steps are reported as not ``ok`` and the caller hands them to ProxQP.

``kkt_adjoint`` is the implicit (OptNet) gradient of the solution for a fixed active set.

At B = 256 and n = 20 numpy's per-call cost (a few us) and its per-matrix LAPACK calls,
not the flops, set the time: the code keeps the number of calls and the size of the
batched factorizations down (closed-form 1 x 1 / 2 x 2 inverses, block-diagonal Hessians
inverted by blocks, the ADMM inverse once per distinct Hessian).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

_RIDGE = 1e-12  # relative ridge on the Schur complement (dependent active rows)


class KKTPoint(NamedTuple):
    """Solution of one active set: ``x`` ``(B, n)``, row multipliers ``lam`` ``(B, r)``
    (> 0: upper active) and bound multipliers ``mu`` ``(B, n)`` (> 0: upper active)."""

    x: np.ndarray
    lam: np.ndarray
    mu: np.ndarray


class ActiveSetResult(NamedTuple):
    """``point`` of the last active set, its signs, ``ok`` ``(B,)`` (certified optimal),
    ``iterations`` ``(B,)`` (KKT solves per element) and ``factors``: ``(idx, KKTFactor)``
    pairs, the factorization each element ``idx`` stopped on (for ``kkt_adjoint``)."""

    point: KKTPoint
    s_box: np.ndarray
    s_row: np.ndarray
    ok: np.ndarray
    iterations: np.ndarray
    factors: tuple = ()


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product ``(B|1, a, b) x (B, b) -> (B, a)``."""
    if M.shape[0] == 1 and v.shape[0] != 1:  # one shared matrix: a single 2-D product
        return v @ M[0].T
    return (M @ v[..., None])[..., 0]


def _mtv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched transposed product ``(B|1, a, b)' x (B, a) -> (B, b)``."""
    if M.shape[0] == 1 and v.shape[0] != 1:
        return v @ M[0]
    return (v[..., None, :] @ M)[..., 0, :]


def block_size(P: np.ndarray, k: int) -> int:
    """``k`` if every ``P`` is block diagonal with ``k x k`` blocks, else 0."""
    n = P.shape[-1]
    if k < 1 or n % k:
        return 0
    mask = np.kron(np.eye(n // k, dtype=bool), np.ones((k, k), dtype=bool))
    return 0 if P[:, ~mask].any() else k


def _inv_small(M: np.ndarray) -> np.ndarray:
    """Inverses of a stack ``(..., k, k)``; 1 x 1 and 2 x 2 in closed form (numpy calls
    LAPACK once per matrix: ~0.35 ms for 2,560 blocks of 2 x 2, against ~0.03 ms here)."""
    k = M.shape[-1]
    with np.errstate(all="ignore"):  # singular: non-finite, which certify rejects
        if k == 1:
            return 1.0 / M
        if k == 2:
            a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
            inv = np.stack([d, -b, -c, a], -1) / (a * d - b * c)[..., None]
            return inv.reshape(M.shape)
    return np.linalg.inv(M)


@functools.lru_cache(maxsize=8)
def block_entries(n: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Entries of the ``k x k`` diagonal blocks of an ``n x n`` matrix, block by block,
    each row-major: flat indices into ``n * n``, their rows and columns, and a diagonal
    mask (all ``(n * k,)``; cached, do not modify)."""
    i, a, b = np.meshgrid(np.arange(n // k), np.arange(k), np.arange(k), indexing="ij")
    rows, cols = (i * k + a).reshape(-1), (i * k + b).reshape(-1)
    return rows * n + cols, rows, cols, (rows == cols).astype(float)


def _reduced_inverse(P: np.ndarray, free: np.ndarray, block: int) -> np.ndarray:
    """``Pt^-1`` ``(B, n, n)`` where ``Pt`` is ``P`` with the rows and columns of the fixed
    variables (``free`` ``(B, n)`` is 0 there) replaced by identity, so it stays SPD.

    A block-diagonal ``P`` (``block``: its ``k x k`` blocks, 0: dense) is reduced and
    inverted block by block, on ``(B, blocks * k * k)`` arrays of its block entries: numpy
    inverts small matrices one LAPACK call each (~2 ms for 256 of 20 x 20), and its
    elementwise loops are slow over short trailing axes such as a block's ``k``.
    """
    Bsz, n, _ = P.shape
    if not block:
        Pt = P * (free[:, :, None] * free[:, None, :])
        Pt[:, np.arange(n), np.arange(n)] += 1.0 - free
        return np.linalg.inv(Pt)
    flat, rows, cols, diag = block_entries(n, block)
    blocks = P.reshape(Bsz, n * n)[:, flat] * (free[:, rows] * free[:, cols])
    blocks += diag * (1.0 - free[:, rows])
    inv = np.zeros((Bsz, n * n))
    inv[:, flat] = _inv_small(blocks.reshape(Bsz, n // block, block, block)).reshape(Bsz, -1)
    return inv.reshape(Bsz, n, n)


class KKTFactor(NamedTuple):
    """The factorized KKT system of one active set per element, shared by the forward
    solve and the adjoint (``kkt_adjoint``), which differ only in the right-hand side.

    ``fixed`` ``(B, n)``: variables on an active bound. ``Pinv`` ``(B, n, n)``: inverse of
    the Hessian with the fixed rows/columns replaced by identity. The active rows of ``G``
    are compacted into ``k`` slots (``k``: the most any element has): ``rows`` ``(B, k)``
    their indices (``r`` in unused slots), ``on`` ``(B, k)`` bool, ``Gc`` ``(B, k, n)`` the
    rows without the fixed columns (zero in unused slots), ``YG = Pinv Gc'`` ``(B, n, k)``,
    the Schur complement ``S0 = Gc YG`` ``(B, k, k)`` and ``Sinv``, the inverse of ``S0``
    with a tiny ridge and identity on the unused slots.
    """

    fixed: np.ndarray
    Pinv: np.ndarray
    rows: np.ndarray
    on: np.ndarray
    Gc: np.ndarray
    YG: np.ndarray
    S0: np.ndarray
    Sinv: np.ndarray

    def take(self, sel: np.ndarray) -> KKTFactor:
        """The factor of the elements ``sel`` (an index or boolean mask over ``B``)."""
        return KKTFactor(*(a[sel] for a in self))


def _compact(mask: np.ndarray) -> np.ndarray:
    """Indices ``(B, k)`` of the ``True`` entries of ``mask`` ``(B, s)`` per row, in order,
    padded with ``s`` (``k``: the largest count)."""
    Bsz, width = mask.shape
    k = int(mask.sum(-1).max(initial=0))
    b, j = np.nonzero(mask)
    slot = np.cumsum(mask, axis=-1)[b, j] - 1
    out = np.full((Bsz, k), width, np.intp)
    out[b, slot] = j
    return out


def kkt_factor(P: np.ndarray, G: np.ndarray | None, s_box: np.ndarray,
               s_row: np.ndarray | None, block: int = 0) -> KKTFactor:
    """Factorize the KKT system of the active set ``(s_box, s_row)`` (shapes as
    ``kkt_solve``); the right-hand sides come later (``kkt_solve``, ``kkt_adjoint``).

    The active bounds fix their variables; the free variables and the multipliers of the
    active rows follow from the Schur complement ``S = G_F P_FF^-1 G_F'``, formed over the
    active rows only (a few of the ``r``), so the batched solves stay ``k x k``.
    """
    Bsz, n = s_box.shape
    fixed = s_box != 0
    Ff = (~fixed).astype(P.dtype)
    Pinv = _reduced_inverse(P, Ff, block)
    r = 0 if G is None else G.shape[-2]
    act = None if r == 0 else s_row != 0
    if act is not None and act.any():
        # A row whose variables are all fixed cannot be enforced: count it inactive (the
        # certificate then catches a violated one) instead of a singular S.
        G2 = G * G
        free_norm = Ff @ G2[0].T if G.shape[0] == 1 else np.einsum("bn,brn->br", Ff, G2)
        act &= free_norm > 1e-20 * G2.sum(-1)
    if act is None or not act.any():
        return KKTFactor(fixed, Pinv, np.zeros((Bsz, 0), np.intp), np.zeros((Bsz, 0), bool),
                         np.zeros((Bsz, 0, n)), np.zeros((Bsz, n, 0)), np.zeros((Bsz, 0, 0)),
                         np.zeros((Bsz, 0, 0)))
    rows = _compact(act)
    on = rows < r
    k = rows.shape[1]
    idx = np.minimum(rows, r - 1)
    Graw = G[0][idx] if G.shape[0] == 1 else np.take_along_axis(G, idx[..., None], 1)
    Gc = Graw * (on[..., None] * Ff[:, None, :])  # fixed columns and unused slots zeroed
    YG = Pinv @ Gc.transpose(0, 2, 1)
    S0 = Gc @ YG
    ridge = _RIDGE * (1.0 + np.abs(S0).max(axis=(1, 2), initial=0.0))
    S = S0.copy()
    S[:, np.arange(k), np.arange(k)] += np.where(on, ridge[:, None], 1.0)
    # the active rows fill the first slots: an element with one or two of them inverts
    # its leading block in closed form (the rest of S is identity); LAPACK for the others
    Sinv = np.broadcast_to(np.eye(k), S.shape).copy()
    few = min(k, 2)
    small = on.sum(-1) <= few
    Sinv[small, :few, :few] = _inv_small(S[small, :few, :few])
    if not small.all():
        with np.errstate(all="ignore"):
            Sinv[~small] = np.linalg.inv(S[~small])
    return KKTFactor(fixed, Pinv, rows, on, Gc, YG, S0, Sinv)


def kkt_point(fac: KKTFactor, P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
              G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
              s_box: np.ndarray, s_row: np.ndarray | None) -> KKTPoint:
    """The ``KKTPoint`` of the factorized active set ``fac`` for ``q`` and the bounds
    (shapes as ``kkt_solve``)."""
    Bsz, n = q.shape
    fixed = fac.fixed
    r = 0 if G is None else G.shape[-2]
    with np.errstate(all="ignore"):
        xb = np.where(s_box > 0, ub, np.where(s_box < 0, lb, 0.0))
        h = np.where(fixed, 0.0, -(q + _mv(P, xb)))
        x_f = _mv(fac.Pinv, h)
        grad = q.copy()
        lam = np.zeros((Bsz, r))
        if fac.on.shape[1]:
            rows = np.minimum(fac.rows, r - 1)  # unused slots read a real row, then masked
            bound = np.where(s_row > 0, u, l) - _mv(G, xb)
            e = np.where(fac.on, np.take_along_axis(bound, rows, -1), 0.0)
            rhs = np.where(fac.on, _mv(fac.Gc, x_f) - e, 0.0)
            lam_c = _mv(fac.Sinv, rhs)
            # The ridge shifts the active rows by ridge * lam (large with big slack
            # multipliers): one refinement step against the unridged S where it shows.
            res = np.where(fac.on, rhs - _mv(fac.S0, lam_c), 0.0)
            big = 1e-13 * (1.0 + np.abs(rhs).max(-1, initial=0.0))
            fix = np.flatnonzero(np.abs(res).max(-1, initial=0.0) > big)
            if fix.size:
                lam_c[fix] += _mv(fac.Sinv[fix], res[fix])
            x_f = x_f - _mv(fac.YG, lam_c)
            lam_pad = np.zeros((Bsz, r + 1))
            np.put_along_axis(lam_pad, fac.rows, lam_c, -1)
            lam = lam_pad[:, :r]
            grad += _mtv(G, lam)
        x = np.where(fixed, xb, x_f)
        grad += _mv(P, x)
    mu = np.where(fixed, -grad, 0.0)
    # stationarity residual on the free variables is checked by ``certify``
    return KKTPoint(x, lam if r else np.zeros((Bsz, 0)), mu)


def kkt_solve(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
              G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
              s_box: np.ndarray, s_row: np.ndarray | None, block: int = 0) -> KKTPoint:
    """Solve the equality QP of the active set ``(s_box, s_row)`` for every element.

    Args:
        P: ``(B, n, n)`` symmetric positive definite. q, lb, ub: ``(B, n)``.
        G: ``(1 or B, r, n)`` or None. l, u: ``(B, r)`` (``+-inf`` for none) or None.
        s_box: ``(B, n)`` signs; s_row: ``(B, r)`` signs or None.
        block: ``block_size(P, k)`` when known (fast path), else 0.

    Returns:
        A ``KKTPoint``; entries are non-finite where the system is singular.
    """
    fac = kkt_factor(P, G, s_box, s_row, block)
    return kkt_point(fac, P, q, lb, ub, G, l, u, s_box, s_row)


def _scale(*arrays: np.ndarray) -> np.ndarray:
    """``1 + max |entries|`` per element over the finite entries (capped at 1e6)."""
    m = np.zeros(arrays[0].shape[0])
    for a in arrays:
        if a.size:
            m = np.maximum(m, np.abs(np.where(np.isfinite(a), a, 0.0)).max(-1).clip(max=1e6))
    return 1.0 + m


def certify(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
            G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
            s_box: np.ndarray, s_row: np.ndarray | None, pt: KKTPoint,
            tol: float = 1e-9) -> np.ndarray:
    """KKT certificate ``(B,)`` bool: feasibility, multiplier signs and stationarity.

    Tolerances are relative: ``tol * (1 + max |bound|)`` for the primal test,
    ``tol * (1 + max |q|, |lam|, |mu|)`` for the dual ones.
    """
    x, lam, mu = pt
    with np.errstate(all="ignore"):
        ok = np.isfinite(x).all(-1) & np.isfinite(lam).all(-1) & np.isfinite(mu).all(-1)
        ptol = tol * _scale(lb, ub)[:, None]
        ok &= ((x >= lb - ptol) & (x <= ub + ptol)).all(-1)
        grad = _mv(P, x) + q + mu
        if lam.shape[-1]:
            gx = _mv(G, x)
            rtol = tol * _scale(l, u)[:, None]
            ok &= ((gx >= l - rtol) & (gx <= u + rtol)).all(-1)
            grad += _mtv(G, lam)
        dtol = tol * _scale(q, lam, mu)[:, None]
        ok &= (s_box * mu >= -dtol).all(-1) & (np.abs(grad) <= dtol).all(-1)
        if lam.shape[-1]:
            ok &= (s_row * lam >= -dtol).all(-1)
    return ok


def _predict(mult: np.ndarray, val: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             c: np.ndarray) -> np.ndarray:
    # semismooth-Newton active-set prediction; +-inf bounds never become active
    with np.errstate(invalid="ignore"):
        up = mult + c * (val - hi) > 0
        down = mult + c * (val - lo) < 0
    return np.where(up, 1, np.where(down, -1, 0)).astype(np.int8)


def solve_active_set(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                     G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
                     max_iter: int = 12, tol: float = 1e-9, s_box0: np.ndarray | None = None,
                     s_row0: np.ndarray | None = None, block: int = 0) -> ActiveSetResult:
    """Primal-dual active-set iteration with a KKT certificate (shapes as ``kkt_solve``).

    Starts from the active set ``(s_box0, s_row0)`` (default: none active). Converged
    elements leave the working batch, so later steps only cost the stragglers.
    """
    Bsz, n = q.shape
    r = 0 if G is None else G.shape[-2]
    s_box = np.zeros((Bsz, n), np.int8) if s_box0 is None else s_box0.astype(np.int8)
    s_row = np.zeros((Bsz, r), np.int8) if s_row0 is None else s_row0.astype(np.int8)
    x, lam, mu = np.zeros((Bsz, n)), np.zeros((Bsz, r)), np.zeros((Bsz, n))
    ok = np.zeros(Bsz, bool)
    iters = np.zeros(Bsz, np.int64)
    # prediction weights: the curvature of each variable, and of each row seen through P^-1
    c_box = np.einsum("bii->bi", P).mean(-1, keepdims=True)
    c_row = None if not r else c_box / np.maximum((G * G).sum(-1), 1e-300)
    idx = np.arange(Bsz)
    shared_G = G is not None and G.shape[0] == 1
    factors = []
    for _ in range(max_iter):
        sub = (P, q, lb, ub, G, l, u) if idx.size == Bsz else (
            P[idx], q[idx], lb[idx], ub[idx],
            None if G is None else (G if shared_G else G[idx]),
            None if l is None else l[idx], None if u is None else u[idx])
        fac = kkt_factor(sub[0], sub[4], s_box[idx], s_row[idx] if r else None, block)
        pt = kkt_point(fac, *sub, s_box[idx], s_row[idx] if r else None)
        iters[idx] += 1
        x[idx], mu[idx] = pt.x, pt.mu
        nb = _predict(pt.mu, pt.x, sub[2], sub[3], c_box[idx])
        same = (nb == s_box[idx]).all(-1)
        if r:
            lam[idx] = pt.lam
            nr = _predict(pt.lam, _mv(sub[4], pt.x), sub[5], sub[6], c_row[idx])
            same &= (nr == s_row[idx]).all(-1)
            s_row[idx] = nr
        s_box[idx] = nb
        bad = ~np.isfinite(pt.x).all(-1)
        done = same | bad
        if done.any():
            d = idx[done]
            sub_d = tuple(None if a is None else a[done] if a.shape[0] == len(idx) else a
                          for a in sub)
            pt_d = KKTPoint(pt.x[done], pt.lam[done] if r else np.zeros((len(d), 0)),
                            pt.mu[done])
            ok[d] = certify(*sub_d, s_box[d], s_row[d] if r else None, pt_d, tol) & ~bad[done]
            factors.append((d, fac.take(done)))
        idx = idx[~done]
        if not idx.size:
            break
    return ActiveSetResult(KKTPoint(x, lam, mu), s_box, s_row, ok, iters, tuple(factors))


def _unique_inverse(P: np.ndarray, make: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``make(P)`` ``(B, n, n)``, a batched inverse, computed once per distinct ``P``.

    The cooperative QP's Hessian depends only on the weights and ``I``: with shared weights
    and a hard switch a batch holds two distinct ones, and a batched 20 x 20 inverse costs
    ~2 ms for B = 256. Duplicates are found by a random projection, then checked exactly
    (a collision only costs the full inverse).
    """
    Bsz = P.shape[0]
    flat = P.reshape(Bsz, -1)
    key = flat @ np.random.default_rng(0).standard_normal(flat.shape[1])
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    if len(first) > Bsz // 2 or not (flat == flat[first[inv]]).all():
        return make(P)
    return make(P[first])[inv]


def admm_signs(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
               G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
               iters: int = 40, sigma: float = 1e-6, alpha: float = 1.6
               ) -> tuple[np.ndarray, np.ndarray]:
    """Active-set guess from a fixed number of batched ADMM (OSQP-type) steps.

    ADMM needs one factorization per problem and then only matrix-vector products, so a
    few dozen steps for the whole batch cost about as much as two batched KKT solves; its
    multipliers identify the active set long before its iterates are accurate. Step sizes
    ``rho`` scale with the curvature of each constraint (``1`` for bounds,
    ``1 / ||G_i||^2`` for rows, times the mean diagonal of ``P``). The bounds and the rows
    are one stacked constraint ``[I; G] x`` with scaled duals ``w = y / rho`` (the same
    iteration, in half the numpy calls: at B = 256 each call costs more than its flops).
    ``alpha`` is OSQP's over-relaxation (its default 1.6): on ``bench.qp``'s batch, 40
    relaxed steps leave 2 of 256 elements uncertified (for ProxQP) against 6 for 40 plain
    ones, at about the same cost.

    Returns:
        ``s_box`` ``(B, n)``, ``s_row`` ``(B, r)`` signs (a guess: certify before use).
    """
    Bsz, n = q.shape
    r = 0 if G is None else G.shape[-2]
    dP = np.einsum("bii->bi", P).mean(-1, keepdims=True)  # (B, 1)
    eye = np.eye(n)[None]
    if r:
        A = np.concatenate([np.broadcast_to(eye, (G.shape[0], n, n)), G], 1)  # (1|B, n+r, n)
        c = np.concatenate([np.ones((G.shape[0], n)), 1.0 / np.maximum((G * G).sum(-1), 1e-300)],
                           -1)
        lo, hi = np.concatenate([lb, l], -1), np.concatenate([ub, u], -1)
    else:
        A, c, lo, hi = eye, np.ones((1, n)), lb, ub
    rho = dP * c  # (B, n + r)
    if A.shape[0] == 1:
        # K = P + sigma I + dP A' diag(c) A: with shared rows, only P differs per element
        M0 = (A[0].T * c[0]) @ A[0]
        Kinv = _unique_inverse(P, lambda Ps: np.linalg.inv(
            Ps + sigma * eye + np.einsum("bii->bi", Ps).mean(-1)[:, None, None] * M0))
    else:
        Kinv = np.linalg.inv(P + sigma * eye + (A.transpose(0, 2, 1) * rho[:, None, :]) @ A)
    x = np.zeros((Bsz, n))
    z, w = np.zeros((Bsz, n + r)), np.zeros((Bsz, n + r))
    with np.errstate(all="ignore"):
        for _ in range(iters):
            d = z - w
            d *= rho
            rhs = _mtv(A, d)
            rhs -= q
            rhs += sigma * x
            x_t = _mv(Kinv, rhs)
            v = _mv(A, x_t)
            v *= alpha
            v += (1.0 - alpha) * z
            v += w
            np.minimum(np.maximum(v, lo, out=z), hi, out=z)
            w = v - z
            x *= 1.0 - alpha
            x += alpha * x_t
    y = rho * w
    return active_signs(y[:, :n]), active_signs(y[:, n:])


def active_signs(z: np.ndarray) -> np.ndarray:
    """Active-set signs from ProxQP multipliers ``(B, k)`` (below the threshold: noise)."""
    tol = 1e-8 * (1.0 + np.abs(z).max(-1, keepdims=True, initial=0.0))
    return np.where(z > tol, 1, np.where(z < -tol, -1, 0)).astype(np.int8)


def kkt_adjoint(P: np.ndarray, G: np.ndarray | None, s_box: np.ndarray,
                s_row: np.ndarray | None, pt: KKTPoint, gx: np.ndarray, block: int = 0,
                factor: KKTFactor | None = None, want: frozenset[str] | None = None
                ) -> dict[str, np.ndarray | None]:
    """Gradients of ``L(x)`` for a fixed active set, given ``gx = dL/dx`` ``(B, n)``.

    With ``K = [[P, E'], [E, 0]]`` (``E`` the active rows: unit rows of the fixed variables
    and the active rows of ``G``) and ``K d = (gx, 0)``: ``dL/dq = -d_x``,
    ``dL/dP = -d_x x'``, ``dL/dG = -(lam d_x' + d_lam x')``, and the active bounds get
    ``d_lam`` (rows) or ``d_mu`` (fixed variables). ``d`` solves the same structured
    system as the forward step, with ``q = -gx`` and zero bounds: pass the forward's
    ``factor`` (``kkt_factor`` of the same ``P, G, s_box, s_row``) and only the
    right-hand side is new.

    Args:
        factor: the forward's ``KKTFactor`` (default: factorized here).
        want: the gradients to form (names as returned); default all.

    Returns:
        ``P`` ``(B, n, n)``, ``q``, ``lb``, ``ub`` ``(B, n)``, ``G`` ``(B, r, n)`` or None,
        ``l``, ``u`` ``(B, r)`` or None (None also where not in ``want``). Non-finite
        entries (singular systems) are zeroed.
    """
    Bsz, n = gx.shape
    zero_n = np.zeros((Bsz, n))
    r = 0 if G is None else G.shape[-2]
    zero_r = np.zeros((Bsz, r)) if r else None
    fac = factor if factor is not None else kkt_factor(P, G, s_box, s_row, block)
    d = kkt_point(fac, P, -gx, zero_n, zero_n, G, zero_r, zero_r, s_box, s_row)
    x = pt.x
    form = {
        "q": lambda: -d.x,
        "P": lambda: -d.x[:, :, None] * x[:, None, :],
        "lb": lambda: np.where(s_box < 0, d.mu, 0.0),
        "ub": lambda: np.where(s_box > 0, d.mu, 0.0),
    }
    if r:
        form |= {
            "G": lambda: -(pt.lam[:, :, None] * d.x[:, None, :]
                           + d.lam[:, :, None] * x[:, None, :]),
            "l": lambda: np.where(s_row < 0, d.lam, 0.0),
            "u": lambda: np.where(s_row > 0, d.lam, 0.0),
        }
    out: dict[str, np.ndarray | None] = dict.fromkeys(("P", "q", "lb", "ub", "G", "l", "u"))
    for k, f in form.items():
        if want is None or k in want:
            v = f()
            out[k] = v if np.isfinite(v).all() else np.nan_to_num(v, nan=0.0, posinf=0.0,
                                                                  neginf=0.0)
    return out
