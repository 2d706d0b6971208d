"""Batched active-set KKT solves of small dense QPs in numpy, with an optimality certificate.

Problem form (one per batch element, as in ``batch_qp``)::

    min_x  1/2 x' P x + q' x   s.t.  lb <= x <= ub,   l <= G x <= u

An active set is a sign per bound, ``s_box`` ``(B, n)`` and ``s_row`` ``(B, r)`` in
``{-1, 0, +1}`` (lower active, inactive, upper active). ``kkt_solve`` solves the equality
QP of a given active set for the whole batch: the active bounds fix their variables, the
remaining (free) variables and the multipliers ``lam`` of the active rows follow from the
Schur complement ``S = G_F P_FF^-1 G_F'`` (two batched ``n x n`` / ``r x r`` solves instead
of one ``(n + r)``-sized KKT solve, about 3x cheaper here). A tiny ridge on ``S`` keeps it
nonsingular when active rows are linearly dependent.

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
"""

from __future__ import annotations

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
    """``point`` of the last active set, its signs, ``ok`` ``(B,)`` (certified optimal) and
    ``iterations`` ``(B,)`` (KKT solves per element)."""

    point: KKTPoint
    s_box: np.ndarray
    s_row: np.ndarray
    ok: np.ndarray
    iterations: np.ndarray


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product ``(B|1, a, b) x (B, b) -> (B, a)``."""
    return (M @ v[..., None])[..., 0]


def block_size(P: np.ndarray, k: int) -> int:
    """``k`` if every ``P`` is block diagonal with ``k x k`` blocks, else 0."""
    n = P.shape[-1]
    if k < 1 or n % k:
        return 0
    mask = np.kron(np.eye(n // k, dtype=bool), np.ones((k, k), dtype=bool))
    return 0 if P[:, ~mask].any() else k


def _solve_spd(Pt: np.ndarray, rhs: np.ndarray, block: int) -> np.ndarray:
    """``Pt^-1 rhs`` for a batch; block-diagonal ``Pt`` through its ``k x k`` blocks.

    numpy solves a batch of small systems one LAPACK call per matrix, and the cost grows
    with the right-hand sides (20 x 20 with 21 of them: ~3 ms for B = 256); the inverse
    of the cooperative QP's block-diagonal Hessian (one ``m x m`` block per step) costs
    ~0.5 ms and a matrix product ~0.1 ms.
    """
    if not block:
        return np.linalg.solve(Pt, rhs)
    Bsz, n, _ = Pt.shape
    nb = n // block
    V = Pt.reshape(Bsz, nb, block, nb, block)
    ar = np.arange(nb)
    inv = np.zeros_like(V)
    inv[:, ar, :, ar, :] = np.linalg.inv(V[:, ar, :, ar, :])
    return inv.reshape(Bsz, n, n) @ rhs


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
    Bsz, n = q.shape
    Db = s_box != 0
    Ff = (~Db).astype(q.dtype)
    xb = np.where(s_box > 0, ub, np.where(s_box < 0, lb, 0.0))
    diag = np.arange(n)
    # Fixed variables: identity rows/columns, so Pt stays SPD and their x_F part is 0.
    Pt = P * (Ff[:, :, None] * Ff[:, None, :])
    Pt[:, diag, diag] += Db
    h = -Ff * (q + _mv(P, xb))
    with np.errstate(all="ignore"):
        if G is None or G.shape[-2] == 0:
            r = 0
            lam = np.zeros((Bsz, 0))
            x_f = _solve_spd(Pt, h[..., None], block)[..., 0]
            grad = _mv(P, np.where(Db, xb, x_f)) + q
        else:
            r = G.shape[-2]
            Gt = G * Ff[:, None, :]  # columns of fixed variables removed
            # A row whose variables are all fixed cannot be enforced: count it inactive
            # (the certificate then catches a violated one) instead of a singular S.
            live = (Gt * Gt).sum(-1) > 1e-20 * (G * G).sum(-1)
            Da = (s_row != 0) & live
            Daf = Da.astype(q.dtype)
            e = np.where(Da, np.where(s_row > 0, u, l), 0.0) - Daf * _mv(G, xb)
            Y = _solve_spd(Pt, np.concatenate([h[..., None], Gt.transpose(0, 2, 1)], -1), block)
            Yh, YG = Y[..., 0], Y[..., 1:]
            S = (Gt @ YG) * (Daf[:, :, None] * Daf[:, None, :])
            ridge = _RIDGE * (1.0 + np.abs(S).max(axis=(1, 2), initial=0.0))
            S0 = S.copy()
            S[:, np.arange(r), np.arange(r)] += Daf * ridge[:, None] + (1.0 - Daf)
            rhs = Daf * (_mv(Gt, Yh) - e)
            lam = np.linalg.solve(S, rhs[..., None])[..., 0]
            # The ridge shifts the active rows by ridge * lam (large with big slack
            # multipliers): one refinement step against the unridged S where it shows.
            res = Daf * (rhs - _mv(S0, lam))
            big = 1e-13 * (1.0 + np.abs(rhs).max(-1, initial=0.0))
            fix = np.flatnonzero(np.abs(res).max(-1, initial=0.0) > big)
            if fix.size:
                lam[fix] += np.linalg.solve(S[fix], res[fix, :, None])[..., 0]
            x_f = Yh - _mv(YG, lam)
            grad = _mv(P, np.where(Db, xb, x_f)) + q + _mv(G.transpose(0, 2, 1), lam)
    x = np.where(Db, xb, x_f)
    mu = np.where(Db, -grad, 0.0)
    # stationarity residual on the free variables is checked by ``certify``
    return KKTPoint(x, lam if r else np.zeros((Bsz, 0)), mu)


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
            grad += _mv(G.transpose(0, 2, 1), lam)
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
    for _ in range(max_iter):
        sub = (P[idx], q[idx], lb[idx], ub[idx],
               None if G is None else (G if shared_G else G[idx]),
               None if l is None else l[idx], None if u is None else u[idx])
        pt = kkt_solve(*sub, s_box[idx], s_row[idx] if r else None, block)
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
        idx = idx[~done]
        if not idx.size:
            break
    return ActiveSetResult(KKTPoint(x, lam, mu), s_box, s_row, ok, iters)


def admm_signs(P: np.ndarray, q: np.ndarray, lb: np.ndarray, ub: np.ndarray,
               G: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
               iters: int = 40, sigma: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Active-set guess from a fixed number of batched ADMM (OSQP-type) steps.

    ADMM needs one factorization per problem and then only matrix-vector products, so a
    few dozen steps for the whole batch cost about as much as two batched KKT solves; its
    multipliers identify the active set long before its iterates are accurate. Step sizes
    ``rho`` scale with the curvature of each constraint (``1`` for bounds,
    ``1 / ||G_i||^2`` for rows, times the mean diagonal of ``P``).

    Returns:
        ``s_box`` ``(B, n)``, ``s_row`` ``(B, r)`` signs (a guess: certify before use).
    """
    Bsz, n = q.shape
    r = 0 if G is None else G.shape[-2]
    dP = np.einsum("bii->bi", P).mean(-1, keepdims=True)  # (B, 1)
    rho_b = np.broadcast_to(dP, (Bsz, n))
    K = P + (sigma * np.eye(n) + np.zeros_like(P))
    K[:, np.arange(n), np.arange(n)] += rho_b
    if r:
        rho_r = dP / np.maximum((G * G).sum(-1), 1e-300)  # (B, r)
        Gt = G.transpose(0, 2, 1)
        K += (Gt * rho_r[:, None, :]) @ G
    Kinv = np.linalg.inv(K)
    x = np.zeros((Bsz, n))
    zb, yb = np.zeros((Bsz, n)), np.zeros((Bsz, n))
    zr, yr = np.zeros((Bsz, r)), np.zeros((Bsz, r))
    shared = r and G.shape[0] == 1
    with np.errstate(all="ignore"):
        for _ in range(iters):
            rhs = sigma * x - q + rho_b * zb - yb
            if r:
                v = rho_r * zr - yr
                rhs += v @ G[0] if shared else _mv(Gt, v)
            x = _mv(Kinv, rhs)
            zb = np.clip(x + yb / rho_b, lb, ub)
            yb += rho_b * (x - zb)
            if r:
                gx = x @ G[0].T if shared else _mv(G, x)
                zr = np.clip(gx + yr / rho_r, l, u)
                yr += rho_r * (gx - zr)
    return active_signs(yb), active_signs(yr)


def active_signs(z: np.ndarray) -> np.ndarray:
    """Active-set signs from ProxQP multipliers ``(B, k)`` (below the threshold: noise)."""
    tol = 1e-8 * (1.0 + np.abs(z).max(-1, keepdims=True, initial=0.0))
    return np.where(z > tol, 1, np.where(z < -tol, -1, 0)).astype(np.int8)


def kkt_adjoint(P: np.ndarray, G: np.ndarray | None, s_box: np.ndarray,
                s_row: np.ndarray | None, pt: KKTPoint, gx: np.ndarray, block: int = 0
                ) -> dict[str, np.ndarray | None]:
    """Gradients of ``L(x)`` for a fixed active set, given ``gx = dL/dx`` ``(B, n)``.

    With ``K = [[P, E'], [E, 0]]`` (``E`` the active rows: unit rows of the fixed variables
    and the active rows of ``G``) and ``K d = (gx, 0)``: ``dL/dq = -d_x``,
    ``dL/dP = -d_x x'``, ``dL/dG = -(lam d_x' + d_lam x')``, and the active bounds get
    ``d_lam`` (rows) or ``d_mu`` (fixed variables). ``d`` solves the same structured
    system as the forward step, with ``q = -gx`` and zero bounds.

    Returns:
        ``P`` ``(B, n, n)``, ``q``, ``lb``, ``ub`` ``(B, n)``, ``G`` ``(B, r, n)`` or None,
        ``l``, ``u`` ``(B, r)`` or None. Non-finite entries (singular systems) are zeroed.
    """
    Bsz, n = gx.shape
    zero_n = np.zeros((Bsz, n))
    r = 0 if G is None else G.shape[-2]
    zero_r = np.zeros((Bsz, r)) if r else None
    d = kkt_solve(P, -gx, zero_n, zero_n, G, zero_r, zero_r, s_box, s_row, block)
    x = pt.x
    out = {
        "q": -d.x,
        "P": -d.x[:, :, None] * x[:, None, :],
        "lb": np.where(s_box < 0, d.mu, 0.0),
        "ub": np.where(s_box > 0, d.mu, 0.0),
        "G": None, "l": None, "u": None,
    }
    if r:
        out["G"] = -(pt.lam[:, :, None] * d.x[:, None, :] + d.lam[:, :, None] * x[:, None, :])
        out["l"] = np.where(s_row < 0, d.lam, 0.0)
        out["u"] = np.where(s_row > 0, d.lam, 0.0)
    return {k: None if v is None else np.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0)
            for k, v in out.items()}
