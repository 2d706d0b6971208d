"""The cooperative layer: a batched, differentiable ProxQP MPC over the horizon H_p.

Paper, "Cooperative network" (with the state eliminated, see ``condensing``)::

    min_U  sum_{i=0}^{H-1} ||u_i - u_R,i||^2_{Q_h} + I ||u_i - u_G,i||^2_{Q_G}
    s.t.   u_min <= u_i <= u_max                     (hard)
           y_min <= y_{i+1} <= y_max,  Y = Phi x_0 + Gamma U   (the safety set S)

Solution strategy, per batch element:

1. the hard-constrained QP goes to ProxQP (``BatchQP`` + ``solve_in_parallel``);
2. where ProxQP does not report it solved (infeasible output bounds, iteration cap), the
   output bounds are softened, ``y_min - s <= y <= y_max + s``, ``s >= 0``, with the exact
   penalty ``w_1 sum(s) + w_2/2 ||s||^2`` and solved again; so a feasible problem gets the
   hard-constrained optimum and an infeasible one the least-violating answer;
3. the active set of ProxQP's answer is polished by a KKT solve in torch, which is also
   what autograd differentiates (``batch_qp.refine``);
4. last-resort safety: non-finite answers fall back to the closed form clamped on the
   input box, and every answer is clamped on the box (both flagged in ``QPStatus``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from guardian_policy.coop import qp_args
from guardian_policy.coop._soft import soft_problem
from guardian_policy.coop.batch_qp import (
    PROXQP_INF,
    BatchSolution,
    ProxQPSettings,
    refine,
    solve_batch,
)
from guardian_policy.coop.condensing import prediction_matrices
from guardian_policy.coop.linear_models import LinearModel
from guardian_policy.utils.checks import check_range, check_tensor


class QPStatus(NamedTuple):
    """What happened per batch element (all tensors ``(B,)`` on the input's device).

    Attributes:
        solved: the answer is certified optimal (KKT refinement) or ProxQP reported solved.
        soft: the softened problem was solved (the hard one was infeasible or not solved).
        slack_used: the answer violates the output bounds by more than 1e-7.
        output_violation: largest violation of ``y_min <= C x_i <= y_max`` (output units).
        refined: the KKT refinement was certified (machine-precision answer).
        clamped: the final safety clamp on ``[u_min, u_max]`` moved the plan by > 1e-9.
        fallback: the solver's answer was unusable; the clamped closed form was returned.
        iterations: ProxQP iterations, both phases.
    """

    solved: torch.Tensor
    soft: torch.Tensor
    slack_used: torch.Tensor
    output_violation: torch.Tensor
    refined: torch.Tensor
    clamped: torch.Tensor
    fallback: torch.Tensor
    iterations: torch.Tensor


class QPResult(NamedTuple):
    """``action`` ``(B, m)``, ``plan`` ``(B, H, m)`` or None, ``status`` or None."""

    action: torch.Tensor
    plan: torch.Tensor | None
    status: QPStatus | None


def _np(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy().clip(-PROXQP_INF, PROXQP_INF))


class CooperativeQP(nn.Module):
    """Differentiable cooperative MPC layer blending pilot ``u_R`` and guardian ``u_G``.

    Without active constraints the answer is ``u = (Q_h + I Q_G)^-1 (Q_h u_R + I Q_G u_G)``;
    with ``I = 0`` it is ``u_R`` projected on the constraints. Weights decide how much
    authority the pilot keeps (a larger ``Q_G`` gives the pilot less).

    Args:
        horizon: prediction horizon ``H_p`` (steps).
        Q_h: pilot weight: a number, ``(m,)`` diagonal, ``(m, m)`` or per-batch
            ``(B, m, m)``; symmetric positive definite.
        Q_G: guardian weight, same forms; symmetric positive semidefinite.
        u_min, u_max: input bounds, a number, ``(m,)`` or ``(B, m)`` (hard constraints).
        A, B, C: optional linear model ``(n, n)``, ``(n, m)``, ``(p, n)`` (or per-batch with a
            leading ``B``); ``B`` is the input matrix here, not the batch size.
        y_min, y_max: output bounds on ``C x_i``, i = 1..H: a number, ``(p,)`` or ``(B, p)``;
            ``+-inf`` entries mean no bound. Need ``A``, ``B``, ``C``.

    Keyword Args:
        slack_weight: L1 weight ``w_1`` of the output slack; the soft answer equals the hard
            one whenever ``w_1`` exceeds the largest output multiplier.
        slack_weight_sq: quadratic slack weight ``w_2`` (makes the soft problem strictly convex).
        eps_abs: ProxQP tolerance. max_iter / max_iter_soft: ProxQP iteration caps per phase.
        num_threads: threads of ``solve_in_parallel`` (default ``torch.get_num_threads()``).
        trainable_weights: register ``Q_h`` and ``Q_G`` as parameters (kept as given; the
            caller keeps them definite).
        refine: active-set KKT refinement: ``"always"``, ``"never"`` (no gradients then) or
            ``"auto"`` (only when autograd needs it; otherwise ProxQP's answer, accurate to
            about ``eps_abs``, is returned, which saves most of the torch overhead).

    Shapes in ``forward``: ``u_pilot``/``u_guardian`` ``(B, m)`` (held over the horizon) or
    plans ``(B, H, m)``; ``intervention`` ``(B,)`` in [0, 1]; ``x0`` ``(B, n)``.

    Examples:
        >>> import torch
        >>> from guardian_policy.coop import CooperativeQP
        >>> qp = CooperativeQP(5, Q_h=1.0 * torch.ones(2), Q_G=3.0 * torch.ones(2),
        ...                    u_min=-torch.ones(2), u_max=torch.ones(2))
        >>> u = qp(torch.zeros(1, 2), torch.full((1, 2), 0.4), torch.ones(1))
        >>> [round(v, 6) for v in u[0].tolist()]
        [0.3, 0.3]
    """

    def __init__(self, horizon: int, Q_h: object, Q_G: object, u_min: object, u_max: object,
                 A: object = None, B: object = None, C: object = None,
                 y_min: object = None, y_max: object = None, *,
                 slack_weight: float = 1e5, slack_weight_sq: float = 1.0,
                 eps_abs: float = 1e-9, max_iter: int = 200, max_iter_soft: int = 2000,
                 num_threads: int | None = None, trainable_weights: bool = False,
                 refine: str = "auto") -> None:
        super().__init__()
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1. Got {horizon!r}.")
        self.horizon = horizon
        u_min_t = qp_args.as_tensor("u_min", u_min)
        m = u_min_t.shape[-1] if u_min_t.ndim else None
        Qh = qp_args.weight_matrix("Q_h", Q_h, m, definite=True)
        m = Qh.shape[-1]
        self.m = m
        QG = qp_args.weight_matrix("Q_G", Q_G, m, definite=False)
        if trainable_weights:
            self.Q_h = nn.Parameter(Qh.clone())
            self.Q_G = nn.Parameter(QG.clone())
        else:
            self.register_buffer("Q_h", Qh)
            self.register_buffer("Q_G", QG)
        self.register_buffer("u_min", qp_args.bound_vector("u_min", u_min, m, allow_inf=False))
        self.register_buffer("u_max", qp_args.bound_vector("u_max", u_max, m, allow_inf=False))
        self._check_box(self.u_min, self.u_max)
        given = [v is not None for v in (A, B, C)]
        if any(given) and not all(given):
            raise ValueError("A, B and C must be given together. Got only some of them.")
        self.has_model = all(given)
        if not self.has_model and (y_min is not None or y_max is not None):
            raise ValueError("y_min/y_max need a model: pass A, B and C. Got no model.")
        if self.has_model:
            A_t = qp_args.model_matrix("A", A, None, None)
            n = A_t.shape[-1]
            self.register_buffer("A", qp_args.model_matrix("A", A_t, n, n))
            self.register_buffer("B", qp_args.model_matrix("B", B, n, m))
            self.register_buffer("C", qp_args.model_matrix("C", C, None, n))
            self.n, self.p = n, self.C.shape[-2]
            inf = float("inf")
            self.register_buffer("y_min", qp_args.bound_vector(
                "y_min", -inf if y_min is None else y_min, self.p, allow_inf=True))
            self.register_buffer("y_max", qp_args.bound_vector(
                "y_max", inf if y_max is None else y_max, self.p, allow_inf=True))
            Phi, Gamma = prediction_matrices(self.A, self.B, self.C, horizon)
            self.register_buffer("_Phi", Phi, persistent=False)
            self.register_buffer("_Gamma", Gamma, persistent=False)
        self.slack_weight = check_range("slack_weight", slack_weight, 0.0, None, low_open=True)
        self.slack_weight_sq = check_range("slack_weight_sq", slack_weight_sq, 0.0, None,
                                           low_open=True)
        check_range("eps_abs", eps_abs, 0.0, None, low_open=True)
        for name, v in (("max_iter", max_iter), ("max_iter_soft", max_iter_soft)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1. Got {v!r}.")
        if num_threads is not None and (not isinstance(num_threads, int) or num_threads < 1):
            raise ValueError(f"num_threads must be None or an integer >= 1. Got {num_threads!r}.")
        if refine not in ("auto", "always", "never"):
            raise ValueError(f"refine must be one of 'auto', 'always', 'never'. Got {refine!r}.")
        self.refine = refine
        self.hard_settings = ProxQPSettings(eps_abs, max_iter, False, num_threads, 1e-8)
        # The softened problem is always feasible: an infeasibility verdict is only noise.
        self.soft_settings = ProxQPSettings(eps_abs, max_iter_soft, True, num_threads, 1e-14)

    @classmethod
    def from_model(cls, model: LinearModel, horizon: int, Q_h: object, Q_G: object,
                   u_min: object, u_max: object, y_min: object = None, y_max: object = None,
                   **kwargs: object) -> CooperativeQP:
        """Build the layer on a ``LinearModel`` (see ``linear_models``)."""
        return cls(horizon, Q_h, Q_G, u_min, u_max, model.A, model.B, model.C, y_min, y_max,
                   **kwargs)

    @staticmethod
    def _check_box(u_min: torch.Tensor, u_max: torch.Tensor) -> None:
        if bool((u_min > u_max).any()):
            raise ValueError(f"u_min must be <= u_max. Got u_min={u_min.tolist()}, "
                             f"u_max={u_max.tolist()}.")

    def _plan_input(self, name: str, value: object, Bsz: int | None) -> torch.Tensor:
        check_tensor(name, value, ndim=(2, 3), shape=(self.m,))
        if Bsz is not None and value.shape[0] != Bsz:
            raise ValueError(f"{name} must have batch size {Bsz}. Got shape {tuple(value.shape)}.")
        v = value.to(device="cpu", dtype=torch.float64)
        if v.ndim == 2:
            return v.unsqueeze(1).expand(-1, self.horizon, -1)
        if v.shape[1] != self.horizon:
            raise ValueError(f"{name} must have H = {self.horizon} steps. "
                             f"Got shape {tuple(value.shape)}.")
        return v

    def forward(self, u_pilot: torch.Tensor, u_guardian: torch.Tensor,
                intervention: torch.Tensor, x0: torch.Tensor | None = None, *,
                return_plan: bool = False, return_status: bool = False,
                **overrides: object) -> torch.Tensor | QPResult:
        """Applied control ``u_0`` of the cooperative QP.

        Args:
            u_pilot: ``u_R``, ``(B, m)`` or ``(B, H, m)``.
            u_guardian: ``u_G``, ``(B, m)`` or ``(B, H, m)``.
            intervention: ``I`` ``(B,)`` in [0, 1] (hard 0/1 or soft).
            x0: initial state ``(B, n)``; required with a model, refused without.
            return_plan: also return the plan ``(B, H, m)``.
            return_status: also return a ``QPStatus``.
            **overrides: per-call values of ``Q_h, Q_G, u_min, u_max, A, B, C, y_min, y_max``
                (same forms as the constructor; pass tensors with ``requires_grad`` to
                differentiate with respect to them).

        Returns:
            ``(B, m)`` on ``u_pilot``'s device and dtype, or a ``QPResult`` if a ``return_*``
            flag is set.
        """
        check_tensor("u_pilot", u_pilot, ndim=(2, 3), shape=(self.m,))
        Bsz = u_pilot.shape[0]
        u_R = self._plan_input("u_pilot", u_pilot, None)
        u_G = self._plan_input("u_guardian", u_guardian, Bsz)
        check_tensor("intervention", intervention, ndim=1)
        if intervention.shape[0] != Bsz:
            raise ValueError(f"intervention must have shape ({Bsz},). "
                             f"Got shape {tuple(intervention.shape)}.")
        I = intervention.to(device="cpu", dtype=torch.float64)
        if bool((I.detach() < 0).any() or (I.detach() > 1).any()):
            raise ValueError(f"intervention must be in [0, 1]. Got values in "
                             f"[{float(I.detach().min()):.3g}, {float(I.detach().max()):.3g}].")
        p = self._params(overrides, Bsz)
        if self.has_model:
            if x0 is None:
                raise ValueError(f"x0 must be given (shape ({Bsz}, {self.n})) for a layer with "
                                 "a model. Got None.")
            check_tensor("x0", x0, ndim=2, shape=(self.n,))
            if x0.shape[0] != Bsz:
                raise ValueError(f"x0 must have shape ({Bsz}, {self.n}). Got {tuple(x0.shape)}.")
            x0_w = x0.to(device="cpu", dtype=torch.float64)
        elif x0 is not None:
            raise ValueError("x0 must be None without a model (A, B, C). Got a tensor.")
        leaves = [u_R, u_G, I, *p.values()] + ([x0_w] if self.has_model else [])
        needs_grad = torch.is_grad_enabled() and any(t.requires_grad for t in leaves)
        do_refine = self.refine == "always" or (self.refine == "auto" and needs_grad)
        plan, status = self._solve(u_R, u_G, I, x0_w if self.has_model else None, p, do_refine)
        plan = plan.to(device=u_pilot.device, dtype=u_pilot.dtype)
        action = plan[:, 0]
        if not (return_plan or return_status):
            return action
        if return_status:
            status = QPStatus(*(t.to(u_pilot.device) for t in status))
        return QPResult(action, plan if return_plan else None,
                        status if return_status else None)

    def _params(self, overrides: dict, Bsz: int) -> dict[str, torch.Tensor]:
        allowed = {"Q_h", "Q_G", "u_min", "u_max", "A", "B", "C", "y_min", "y_max"}
        unknown = set(overrides) - allowed
        if unknown:
            raise TypeError(f"forward got unexpected keyword arguments {sorted(unknown)}; "
                            f"overrides must be among {sorted(allowed)}.")
        m = self.m
        p = {}
        for name, definite in (("Q_h", True), ("Q_G", False)):
            v = overrides.get(name)
            p[name] = (getattr(self, name).to("cpu", torch.float64) if v is None
                       else qp_args.weight_matrix(name, v, m, definite=definite))
        for name in ("u_min", "u_max"):
            v = overrides.get(name)
            p[name] = (getattr(self, name).to("cpu", torch.float64) if v is None
                       else qp_args.bound_vector(name, v, m, allow_inf=False))
        if "u_min" in overrides or "u_max" in overrides:
            self._check_box(p["u_min"].detach(), p["u_max"].detach())
        if self.has_model:
            model_given = any(k in overrides for k in ("A", "B", "C"))
            n, pd = self.n, self.p
            for name, rows, cols in (("A", n, n), ("B", n, m), ("C", pd, n)):
                v = overrides.get(name)
                p[name] = (getattr(self, name).to("cpu", torch.float64) if v is None
                           else qp_args.model_matrix(name, v, rows, cols))
            for name in ("y_min", "y_max"):
                v = overrides.get(name)
                p[name] = (getattr(self, name).to("cpu", torch.float64) if v is None
                           else qp_args.bound_vector(name, v, pd, allow_inf=True))
            if model_given:
                p["Phi"], p["Gamma"] = prediction_matrices(p["A"], p["B"], p["C"], self.horizon)
            else:
                p["Phi"] = self._Phi.to("cpu", torch.float64)
                p["Gamma"] = self._Gamma.to("cpu", torch.float64)
        elif any(k in overrides for k in ("A", "B", "C", "y_min", "y_max")):
            raise ValueError("A, B, C, y_min, y_max overrides need a layer built with a model.")
        for name, t in p.items():
            qp_args.batch_of(name, t, Bsz)
        return p

    def _solve(self, u_R: torch.Tensor, u_G: torch.Tensor, I: torch.Tensor,
               x0: torch.Tensor | None, p: dict, do_refine: bool
               ) -> tuple[torch.Tensor, QPStatus]:
        Bsz, H, m = u_R.shape
        nU = H * m
        Q_h, Q_G = p["Q_h"], p["Q_G"]
        W = Q_h + I.view(-1, 1, 1) * Q_G  # (B, m, m): Hessian block of every step
        eye_H = torch.eye(H, dtype=W.dtype)
        P = torch.einsum("hk,bij->bhikj", eye_H, W).reshape(Bsz, nU, nU)
        q = -(torch.einsum("bij,bhj->bhi", Q_h.expand(Bsz, m, m), u_R)
              + I.view(-1, 1, 1) * torch.einsum("bij,bhj->bhi", Q_G.expand(Bsz, m, m), u_G))
        q = q.reshape(Bsz, nU)
        lb = p["u_min"].repeat(1, H).expand(Bsz, nU)
        ub = p["u_max"].repeat(1, H).expand(Bsz, nU)
        G = l = u = None
        if self.has_model:
            G = p["Gamma"]  # (1 or B, H p, H m)
            f = (p["Phi"] @ x0.unsqueeze(-1)).squeeze(-1)  # (B, H p): free response
            l = p["y_min"].repeat(1, H) - f
            u = p["y_max"].repeat(1, H) - f
        sol = solve_batch(_np(P), _np(q), _np(lb), _np(ub), None if G is None else _np(G),
                          None if l is None else _np(l), None if u is None else _np(u),
                          self.hard_settings)
        soft = torch.zeros(Bsz, dtype=torch.bool)
        iters = torch.as_tensor(sol.iterations)
        if self.has_model and not sol.solved.all():
            soft = torch.as_tensor(~sol.solved)
        idx_h = torch.nonzero(~soft).flatten()
        parts, order = [], []
        refined = torch.zeros(Bsz, dtype=torch.bool)
        solved = torch.as_tensor(sol.solved).clone()
        if idx_h.numel():
            sub = _subset(sol, idx_h.numpy())
            if do_refine:
                x_h, ok_h = refine(P[idx_h], q[idx_h], lb[idx_h], ub[idx_h],
                                   None if G is None else G[idx_h] if G.shape[0] > 1 else G,
                                   None if l is None else l[idx_h],
                                   None if u is None else u[idx_h], sub)
            else:
                x_h, ok_h = torch.from_numpy(sub.x), torch.zeros(len(sub.x), dtype=torch.bool)
            parts.append(x_h)
            order.append(idx_h)
            refined[idx_h] = ok_h
        idx_s = torch.nonzero(soft).flatten()
        if idx_s.numel():
            prob = soft_problem(P[idx_s], q[idx_s], lb[idx_s], ub[idx_s],
                                G[idx_s] if G.shape[0] > 1 else G, l[idx_s], u[idx_s],
                                self.slack_weight, self.slack_weight_sq)
            sol_s = solve_batch(*(None if t is None else _np(t) for t in prob),
                                self.soft_settings)
            if do_refine:
                x_s, ok_s = refine(*prob, sol_s)
            else:
                x_s, ok_s = torch.from_numpy(sol_s.x), torch.zeros(len(sol_s.x), dtype=torch.bool)
            parts.append(x_s[:, :nU])
            order.append(idx_s)
            refined[idx_s] = ok_s
            solved[idx_s] = torch.as_tensor(sol_s.solved)
            iters[idx_s] += torch.as_tensor(sol_s.iterations)
        perm = torch.cat(order)
        U = torch.cat(parts)[torch.argsort(perm)]  # (B, nU) back in batch order
        solved |= refined
        with torch.no_grad():
            fallback = ~torch.isfinite(U).all(-1)
        if bool(fallback.any()):
            # Closed form of the box-free problem, then the box: never NaN, never outside.
            u_cf = torch.linalg.solve(W.expand(Bsz, m, m).unsqueeze(1),
                                      -q.view(Bsz, H, m).unsqueeze(-1)).squeeze(-1)
            U = torch.where(fallback.unsqueeze(-1), u_cf.reshape(Bsz, nU).nan_to_num(0.0), U)
            solved &= ~fallback
        U_box = torch.minimum(torch.maximum(U, lb), ub)
        with torch.no_grad():
            clamped = ((U_box - U).abs() > 1e-9).any(-1)
        U = U + (U_box - U).detach()  # values inside the box, gradient of the QP solution
        if self.has_model:
            with torch.no_grad():
                gu = (G @ U.detach().unsqueeze(-1)).squeeze(-1)
                viol = torch.maximum(gu - u, l - gu).clamp(min=0).amax(-1)
        else:
            viol = torch.zeros(Bsz, dtype=torch.float64)
        status = QPStatus(solved=solved, soft=soft, slack_used=viol > 1e-7,
                          output_violation=viol, refined=refined, clamped=clamped,
                          fallback=fallback, iterations=iters)
        return U.view(Bsz, H, m), status


def _subset(sol: BatchSolution, idx: np.ndarray) -> BatchSolution:
    return BatchSolution(x=sol.x[idx], z_box=sol.z_box[idx], z_row=sol.z_row[idx],
                         solved=sol.solved[idx], iterations=sol.iterations[idx])
