"""The cooperative layer: a batched, differentiable ProxQP MPC over the horizon H_p.

Paper, "Cooperative network" (with the state eliminated, see ``condensing``)::

    min_U  sum_{i=0}^{H-1} ||u_i - u_R,i||^2_{Q_h} + I ||u_i - u_G,i||^2_{Q_G}
    s.t.   u_min <= u_i <= u_max                     (hard)
           y_min <= y_{i+1} <= y_max,  Y = Phi x_0 + Gamma U   (the safety set S)

What is solved how (per batch element; ``QPStatus.path`` says which, codes in ``solver.core``):

- no model and diagonal weights: the exact closed form (the QP separates per input), for
  any batch size;
- B = 1 without gradients (the control loop): ProxQP on the hard problem, one persistent
  ``proxqp.dense.QP`` updated in place (``solver.fast``), through a lean step that skips the
  batch bookkeeping (``CooperativeQP._step``);
- batches, and anything that needs gradients: a batched, ADMM-seeded active-set step in
  numpy whose answer is kept only where it passes a KKT certificate (then it is the exact
  optimum); ProxQP (``BatchQP`` + ``solve_in_parallel``) solves every element that does not
  certify (``refine="never"``: ProxQP for all elements, no closed form or shortcut, no
  gradients);
- where ProxQP does not report the hard problem solved (infeasible output bounds, iteration
  cap), the output bounds are softened, ``y_min - s <= y <= y_max + s``, ``s >= 0``, with
  the exact penalty ``w_1 sum(s) + w_2/2 ||s||^2`` and ProxQP solves that; so a feasible
  problem gets the hard-constrained optimum and an infeasible one the least-violating one;
- with gradients (or ``refine="always"``) ProxQP's answers are polished on their active set
  and kept polished where that certifies; the gradient is the implicit (OptNet) gradient
  of the QP on each element's active set (``active_set.kkt_adjoint``, batched numpy);
- last-resort safety: non-finite answers fall back to the box-free optimum clamped on the
  box, and every answer is clamped on the box (both flagged in ``QPStatus``).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import proxsuite
import torch
from torch import nn

from guardian_policy.coop.linear_models import LinearModel
from guardian_policy.coop.solver import args as qp_args
from guardian_policy.coop.solver.active_set import block_entries
from guardian_policy.coop.solver.batch import ProxQPSettings
from guardian_policy.coop.solver.condensing import prediction_matrices
from guardian_policy.coop.solver.core import (
    PATH_CLOSED_FORM,
    PATH_FALLBACK,
    PATH_NAMES,
    PATH_PROXQP,
    PATH_PROXQP_SOFT,
    CoreResult,
    QPSolutionFn,
    solve_core,
)
from guardian_policy.coop.solver.fast import NumpyProblem, PersistentProxQP
from guardian_policy.utils.checks import check_finite, check_range, check_tensor

__all__ = ["PATH_NAMES", "CooperativeQP", "QPResult", "QPStatus"]

_SOLVED = proxsuite.proxqp.PROXQP_SOLVED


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
        iterations: ProxQP iterations, both phases (0 where ProxQP was not called).
        path: which path produced the answer, an index into ``PATH_NAMES``
            (``closed_form``, ``active_set``, ``proxqp``, ``proxqp_soft``, ``fallback``;
            see the module docstring).
    """

    solved: torch.Tensor
    soft: torch.Tensor
    slack_used: torch.Tensor
    output_violation: torch.Tensor
    refined: torch.Tensor
    clamped: torch.Tensor
    fallback: torch.Tensor
    iterations: torch.Tensor
    path: torch.Tensor


class QPResult(NamedTuple):
    """``action`` ``(B, m)``, ``plan`` ``(B, H, m)`` or None, ``status`` or None."""

    action: torch.Tensor
    plan: torch.Tensor | None
    status: QPStatus | None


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
        refine: ``"auto"`` (certified active-set shortcut for batches and with gradients,
            ProxQP polished on its active set when autograd needs it; at B = 1 without
            gradients ProxQP's answer, accurate to about ``eps_abs``), ``"always"``
            (shortcut and polishing at every batch size) or ``"never"`` (ProxQP for every
            element, no closed form, no shortcut, unpolished, no gradients).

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
        # gradient-free fast path: cached numpy condensing and a persistent B = 1 ProxQP
        self._np_problem = NumpyProblem(horizon)
        self._single = PersistentProxQP()
        # the control-loop step (``_step``): what the general path answers at B = 1
        # without gradients (ProxQP on the hard problem with a model, the closed form
        # without), minus its checks' and bookkeeping's cost
        self._step_ok = refine == "auto" or (self.has_model and refine == "never")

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
        if not qp_args.plain(value, (2, 3), self.m):  # the full check only to word the error
            check_tensor(name, value, ndim=(2, 3), shape=(self.m,), finite=False)
        if Bsz is not None and value.shape[0] != Bsz:
            raise ValueError(f"{name} must have batch size {Bsz}. Got shape {tuple(value.shape)}.")
        v = check_finite(name, value.to(device="cpu", dtype=torch.float64))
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
        if self._step_ok and not overrides:
            out = self._step(u_pilot, u_guardian, intervention, x0, return_plan, return_status)
            if out is not None:
                return out
        Bsz = u_pilot.shape[0]
        u_R = self._plan_input("u_pilot", u_pilot, None)
        u_G = self._plan_input("u_guardian", u_guardian, Bsz)
        if not qp_args.plain(intervention, (1,), None):
            check_tensor("intervention", intervention, ndim=1, finite=False)
        if intervention.shape[0] != Bsz:
            raise ValueError(f"intervention must have shape ({Bsz},). "
                             f"Got shape {tuple(intervention.shape)}.")
        I = check_finite("intervention", intervention.to(device="cpu", dtype=torch.float64))
        I_np = I.detach().numpy()
        if I_np.min() < 0 or I_np.max() > 1:
            raise ValueError(f"intervention must be in [0, 1]. Got values in "
                             f"[{I_np.min():.3g}, {I_np.max():.3g}].")
        p = self._params(overrides, Bsz)
        if self.has_model:
            if x0 is None:
                raise ValueError(f"x0 must be given (shape ({Bsz}, {self.n})) for a layer with "
                                 "a model. Got None.")
            if not qp_args.plain(x0, (2,), self.n):
                check_tensor("x0", x0, ndim=2, shape=(self.n,), finite=False)
            if x0.shape[0] != Bsz:
                raise ValueError(f"x0 must have shape ({Bsz}, {self.n}). Got {tuple(x0.shape)}.")
            x0_w = check_finite("x0", x0.to(device="cpu", dtype=torch.float64))
        elif x0 is not None:
            raise ValueError("x0 must be None without a model (A, B, C). Got a tensor.")
        leaves = [u_R, u_G, I, *p.values()] + ([x0_w] if self.has_model else [])
        needs_grad = (self.refine != "never" and torch.is_grad_enabled()
                      and any(t.requires_grad for t in leaves))
        x0_w = x0_w if self.has_model else None
        if needs_grad:
            U, res, prob = self._solve_grad(u_R, u_G, I, x0_w, p)
        else:
            prob = self._np_problem.build(p, u_R.detach().numpy(), u_G.detach().numpy(), I_np,
                                          None if x0_w is None else x0_w.detach().numpy())
            res = solve_core(*prob, **self._core_kwargs(Bsz, polish=self.refine == "always"))
            U = torch.from_numpy(res.x)
        plan = U.view(Bsz, self.horizon, self.m).to(device=u_pilot.device, dtype=u_pilot.dtype)
        action = plan[:, 0]
        if not (return_plan or return_status):
            return action
        status = self._status(res, prob, u_pilot.device) if return_status else None
        return QPResult(action, plan if return_plan else None, status)

    def _step(self, u_pilot: object, u_guardian: object, intervention: object, x0: object,
              return_plan: bool, return_status: bool) -> torch.Tensor | QPResult | None:
        """``forward`` at B = 1 without gradients (the control loop) on plain inputs.

        The answer of the general path, without torch ops or per-batch bookkeeping: with a
        model the same ProxQP solve of the same hard problem (~40 us against ~180 us
        around a ~120 us solve); without one, where the weights are diagonal, the same
        closed form. Returns None where anything is not plain: other shapes or dtypes,
        non-finite values, ``I`` outside [0, 1], per-batch or non-diagonal parameters
        without a model, gradients needed; the general path then checks and words the
        error. Where ProxQP does not report the hard problem solved, ``solve_core`` takes
        over (the softened problem).
        """
        H, m = self.horizon, self.m
        uR = _step_array(u_pilot, ((1, m), (1, H, m)))
        uG = _step_array(u_guardian, ((1, m), (1, H, m)))
        I = _step_array(intervention, ((1,),))
        x = _step_array(x0, ((1, self.n),)) if self.has_model else None
        # a model needs a plain x0, none refuses one: the general path words either error
        if uR is None or uG is None or I is None or (x is None if self.has_model else x0 is not None):
            return None
        I = float(I[0])
        # NaN or inf anywhere makes the sum non-finite (a finite overflow only costs the
        # general path's exact check)
        if not (0.0 <= I <= 1.0 and math.isfinite(
                float(uR.sum()) + float(uG.sum()) + (0.0 if x is None else float(x.sum())))):
            return None
        p = self._params({}, 1)
        if torch.is_grad_enabled() and (
                any(t is not None and t.requires_grad for t in (u_pilot, u_guardian, intervention, x0))
                or any(t.requires_grad for t in p.values())):
            return None
        if not self.has_model:
            U_box = self._np_problem.closed_form_step(p, uR, uG, I)
            if U_box is None:
                return None
            core = CoreResult(U_box[None], np.full(1, PATH_CLOSED_FORM, np.int8), np.ones(1, bool),
                              np.ones(1, bool), np.zeros(1, bool), np.zeros(1, np.int64)
                              ) if return_status else None
            return self._step_result(U_box, core, None, u_pilot, return_plan, return_status)
        prob = self._np_problem.step(p, uR, uG, I, x)
        if prob is None:
            return None
        res = self._single.solve_one(prob.P, prob.q, prob.parts["G"], prob.lo, prob.hi,
                                     self.hard_settings)
        U = np.array(res.x)
        core = None
        if res.info.status == _SOLVED and math.isfinite(float(U.sum())):
            U_box = np.minimum(np.maximum(U, prob.parts["lb"][0]), prob.parts["ub"][0])
        else:  # the soft problem (or the fallback): the general core, which takes ProxQP's
            # hard answer from the persistent problem instead of solving it again
            core = solve_core(*prob.arrays(), **self._core_kwargs(1, polish=False))
            U_box = core.x[0]
        if core is None and return_status:
            core = CoreResult(U_box[None], np.full(1, PATH_PROXQP, np.int8), np.ones(1, bool),
                              np.zeros(1, bool), np.array([np.abs(U_box - U).max() > 1e-9]),
                              np.array([res.info.iter], np.int64))
        return self._step_result(U_box, core, prob.arrays() if return_status else None, u_pilot,
                                 return_plan, return_status)

    def _step_result(self, U_box: np.ndarray, core: CoreResult | None, prob: tuple | None,
                     u_pilot: torch.Tensor, return_plan: bool, return_status: bool
                     ) -> torch.Tensor | QPResult:
        """:meth:`_step`'s answer from the plan ``U_box`` ``(H m,)``, its ``core`` and
        problem ``prob`` (``solver.batch`` form; both only where ``return_status``)."""
        plan = torch.from_numpy(U_box.reshape(1, self.horizon, self.m))
        if u_pilot.dtype != torch.float64 or not u_pilot.is_cpu:
            plan = plan.to(device=u_pilot.device, dtype=u_pilot.dtype)
        action = plan.select(1, 0)
        if not (return_plan or return_status):
            return action
        if not return_status:
            return QPResult(action, plan if return_plan else None, None)
        return QPResult(action, plan if return_plan else None,
                        self._status(core, prob, u_pilot.device))

    def _core_kwargs(self, Bsz: int, polish: bool) -> dict:
        # B = 1 without gradients is the control loop: ProxQP on a persistent problem.
        never = self.refine == "never"
        shortcut = not never and (Bsz > 1 or polish)
        return dict(hard=self.hard_settings, soft=self.soft_settings, w1=self.slack_weight,
                    w2=self.slack_weight_sq, polish=polish, shortcut=shortcut,
                    closed_form=not never, solver=self._single, block=self.m)

    def _params(self, overrides: dict, Bsz: int) -> dict[str, torch.Tensor]:
        if not overrides:
            # The layer's own parameters rarely change between control steps: reuse the
            # converted dict while every source tensor is the same object, unmodified
            # (in-place edits and optimizer steps bump ``_version``).
            names = ("Q_h", "Q_G", "u_min", "u_max") + (("A", "B", "C", "y_min", "y_max")
                                                        if self.has_model else ())
            own = {**self._buffers, **self._parameters}  # nn.Module.__getattr__ is slow
            key = (Bsz, *((id(t), t._version, t.requires_grad) for t in
                          (own[k] for k in names)))
            cached = self.__dict__.get("_params_cache")
            if cached is not None and cached[0] == key:
                return cached[1]
            p = self._params_uncached(overrides, Bsz)
            self.__dict__["_params_cache"] = (key, p)
            return p
        return self._params_uncached(overrides, Bsz)

    def _params_uncached(self, overrides: dict, Bsz: int) -> dict[str, torch.Tensor]:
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
            n, pd = self.n, self.p
            for name, rows, cols in (("A", n, n), ("B", n, m), ("C", pd, n)):
                v = overrides.get(name)
                p[name] = (getattr(self, name).to("cpu", torch.float64) if v is None
                           else qp_args.model_matrix(name, v, rows, cols))
            for name in ("y_min", "y_max"):
                v = overrides.get(name)
                p[name] = (getattr(self, name).to("cpu", torch.float64) if v is None
                           else qp_args.bound_vector(name, v, pd, allow_inf=True))
            p["Phi"], p["Gamma"] = self._condensed(p["A"], p["B"], p["C"])
        elif any(k in overrides for k in ("A", "B", "C", "y_min", "y_max")):
            raise ValueError("A, B, C, y_min, y_max overrides need a layer built with a model.")
        for name, t in p.items():
            qp_args.batch_of(name, t, Bsz)
        return p

    def _condensed(self, A: torch.Tensor, B: torch.Tensor, C: torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """``prediction_matrices`` of the current ``A, B, C``, recomputed only when one of
        them is another tensor or was edited in place (the cache holds the tensors, so
        their ids stay theirs); never cached where autograd records them (a graph serves
        one backward)."""
        if A.requires_grad or B.requires_grad or C.requires_grad:
            return prediction_matrices(A, B, C, self.horizon)
        key = tuple((id(t), t._version) for t in (A, B, C))
        cached = self.__dict__.get("_condensed_cache")
        if cached is None or cached[0] != key:
            cached = (key, (A, B, C), prediction_matrices(A, B, C, self.horizon))
            self.__dict__["_condensed_cache"] = cached
        return cached[2]

    def _solve_grad(self, u_R: torch.Tensor, u_G: torch.Tensor, I: torch.Tensor,
                    x0: torch.Tensor | None, p: dict
                    ) -> tuple[torch.Tensor, CoreResult, tuple[np.ndarray | None, ...]]:
        """The QP as differentiable torch tensors, solved by ``QPSolutionFn``.

        Returns ``U`` ``(B, H m)``, the core's result and the problem as numpy arrays.
        """
        Bsz, H, m = u_R.shape
        nU = H * m
        Q_h, Q_G = p["Q_h"], p["Q_G"]
        W = Q_h + I.view(-1, 1, 1) * Q_G  # (B, m, m): Hessian block of every step
        # block diagonal, one W per step, by one scatter: forward and backward ~0.3 ms at
        # B = 256, against ~1.3 ms for an einsum with eye(H)
        P = W.new_zeros(Bsz, nU * nU)
        P[:, torch.from_numpy(block_entries(nU, m)[0])] = W.reshape(Bsz, m * m).repeat(1, H)
        P = P.view(Bsz, nU, nU)
        q = -(u_R @ Q_h.transpose(-1, -2) + I.view(-1, 1, 1) * (u_G @ Q_G.transpose(-1, -2)))
        q = q.reshape(Bsz, nU)
        lb = p["u_min"].repeat(1, H).expand(Bsz, nU)
        ub = p["u_max"].repeat(1, H).expand(Bsz, nU)
        G = l = u = None
        if self.has_model:
            G = p["Gamma"]  # (1 or B, H p, H m)
            f = (p["Phi"] @ x0.unsqueeze(-1)).squeeze(-1)  # (B, H p): free response
            l = p["y_min"].repeat(1, H) - f
            u = p["y_max"].repeat(1, H) - f
        out: dict = {}
        U = QPSolutionFn.apply(P, q, lb, ub, G, l, u, self._core_kwargs(Bsz, polish=True), out)
        prob = tuple(None if t is None else t.detach().numpy() for t in (P, q, lb, ub, G, l, u))
        return U, out["result"], prob

    def _status(self, res: CoreResult, prob: tuple, device: torch.device) -> QPStatus:
        Bsz = res.x.shape[0]
        if self.has_model:
            G, l, u = prob[4], prob[5], prob[6]
            gu = (G @ res.x[..., None])[..., 0]
            viol = np.maximum(gu - u, l - gu).clip(min=0).max(-1)
        else:
            viol = np.zeros(Bsz)
        arrays = dict(solved=res.solved, soft=res.path == PATH_PROXQP_SOFT,
                      slack_used=viol > 1e-7, output_violation=viol, refined=res.refined,
                      clamped=res.clamped, fallback=res.path == PATH_FALLBACK,
                      iterations=res.iterations, path=res.path.astype(np.int64))
        return QPStatus(**{k: torch.from_numpy(np.ascontiguousarray(v)).to(device)
                           for k, v in arrays.items()})


def _step_array(t: object, shapes: tuple[tuple[int, ...], ...]) -> np.ndarray | None:
    """A float64 numpy view of ``t`` if it is a floating tensor of one of ``shapes``."""
    if not isinstance(t, torch.Tensor) or t.shape not in shapes or not t.is_floating_point():
        return None
    if t.requires_grad:
        t = t.detach()
    if t.dtype != torch.float64 or not t.is_cpu:
        t = t.to(device="cpu", dtype=torch.float64)
    return t.numpy()


def default_qp(action_space: Any, horizon: int = 10, guardian_weight: float = 50.0) -> CooperativeQP:
    """A model-free cooperative QP on the action box: with ``I = 1`` the guardian's weight
    50x the pilot's gives it about 98% of the authority, as the paper's "fully regulated by
    u_G" intervention.

    Args:
        action_space: the env's ``gymnasium.spaces.Box`` (its ``shape`` ``(m,)``, ``low`` and
            ``high``).
        horizon: the QP's horizon ``H_p``.
        guardian_weight: ``Q_G / Q_h`` per action entry.
    """
    m = int(action_space.shape[0])
    return CooperativeQP(horizon, Q_h=torch.ones(m), Q_G=guardian_weight * torch.ones(m),
                         u_min=torch.as_tensor(action_space.low, dtype=torch.float32),
                         u_max=torch.as_tensor(action_space.high, dtype=torch.float32))
