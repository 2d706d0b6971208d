"""Linear prediction models for the cooperative QP: ``x_{i+1} = A x_i + B u_i``, ``y = C x``.

Available now:

======================  =====================================  ===========================
constructor             state / input / output                 source
======================  =====================================  ===========================
``double_integrator``   (positions, velocities) / accelerations  exact zero-order-hold
                        / positions                              discretization
``fit_linear_model``    whatever the logged data holds          least squares on
                                                                 recorded transitions
======================  =====================================  ===========================

``fixed_wing_model`` (CanyonRun, JSBSim): roll/pitch stick to bank, roll rate, height and
climb rate, identified by :mod:`~guardian_policy.coop.identify_fixed_wing` with the
procedure below. ``quadrotor_velocity_model`` (ForestTarget, RotorPy) stays a hook until
that environment exists: inventing "identified" matrices would only hide that.

Identification procedure:

1. Fly the environment with the scripted baseline plus a persistently exciting input
   (for example a pseudo-random binary sequence of +-20 % of the input range on each
   channel) at the control period ``dt`` the policy runs at; log ``x_k``, ``u_k``,
   ``x_{k+1}`` and the constrained outputs ``y_k`` around the trim condition.
2. Call ``fit_linear_model(x, u, x_next, y, dt)``: least squares for ``[A B]`` and ``C``.
3. Validate on held-out episodes with ``condensing.simulate`` over the QP horizon ``H_p``
   and record the horizon prediction error next to the model (the output bounds of the
   QP should be tightened by that error).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from guardian_policy.utils.checks import check_range, check_tensor


@dataclass(frozen=True)
class LinearModel:
    """A discrete-time linear model ``x_{i+1} = A x_i + B u_i``, ``y_i = C x_i``.

    Attributes:
        A: state matrix ``(n, n)``.
        B: input matrix ``(n, m)``.
        C: output matrix ``(p, n)`` selecting the constrained outputs (the safety set S).
        dt: sampling period in seconds (the control period the QP runs at).
    """

    A: torch.Tensor
    B: torch.Tensor
    C: torch.Tensor
    dt: float

    def __post_init__(self) -> None:
        check_tensor("A", self.A, ndim=2)
        check_tensor("B", self.B, ndim=2)
        check_tensor("C", self.C, ndim=2)
        n = self.A.shape[0]
        if self.A.shape[1] != n:
            raise ValueError(f"A must be square (n, n). Got shape {tuple(self.A.shape)}.")
        if self.B.shape[0] != n:
            raise ValueError(f"B must have shape ({n}, m). Got shape {tuple(self.B.shape)}.")
        if self.C.shape[1] != n:
            raise ValueError(f"C must have shape (p, {n}). Got shape {tuple(self.C.shape)}.")
        check_range("dt", self.dt, 0.0, None, low_open=True)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Output dimension."""
        return self.C.shape[0]


def double_integrator(dt: float = 0.1, dims: int = 1, *, dtype: torch.dtype = torch.float64
                      ) -> LinearModel:
    """Double integrator per axis, exactly discretized with a zero-order hold.

    State ``(p_1 .. p_d, v_1 .. v_d)``, input accelerations ``(a_1 .. a_d)``, output the
    positions. For ``dims=2`` this is the benchmark model (``n = 4``, ``m = 2``, ``p = 2``).

    Args:
        dt: sampling period in seconds (> 0).
        dims: number of independent axes (>= 1).
        dtype: floating dtype of the matrices.

    Returns:
        ``LinearModel`` with ``A = [[I, dt I], [0, I]]``, ``B = [[dt^2/2 I], [dt I]]``,
        ``C = [I, 0]``.
    """
    dt = check_range("dt", dt, 0.0, None, low_open=True)
    if isinstance(dims, bool) or not isinstance(dims, int) or dims < 1:
        raise ValueError(f"dims must be an integer >= 1. Got {dims!r}.")
    eye = torch.eye(dims, dtype=dtype)
    zero = torch.zeros(dims, dims, dtype=dtype)
    A = torch.cat([torch.cat([eye, dt * eye], 1), torch.cat([zero, eye], 1)], 0)
    B = torch.cat([0.5 * dt * dt * eye, dt * eye], 0)
    C = torch.cat([eye, zero], 1)
    return LinearModel(A=A, B=B, C=C, dt=dt)


def fit_linear_model(x: torch.Tensor, u: torch.Tensor, x_next: torch.Tensor, y: torch.Tensor,
                     dt: float) -> LinearModel:
    """Least-squares identification of ``A``, ``B``, ``C`` from logged transitions.

    Solves ``min ||x_next - [A B] [x; u]||`` and ``min ||y - C x||`` over all samples.

    Args:
        x: states ``(N, n)``.
        u: inputs ``(N, m)``.
        x_next: next states ``(N, n)``.
        y: outputs at ``x`` ``(N, p)``.
        dt: sampling period of the log in seconds.

    Returns:
        The fitted ``LinearModel`` (float64).

    Raises:
        ValueError: mismatched sample counts or too few samples for the unknowns.
    """
    check_tensor("x", x, ndim=2)
    check_tensor("u", u, ndim=2)
    check_tensor("x_next", x_next, ndim=2, shape=(x.shape[1],))
    check_tensor("y", y, ndim=2)
    N, n = x.shape
    if not (u.shape[0] == x_next.shape[0] == y.shape[0] == N):
        raise ValueError(
            "x, u, x_next and y must have the same number of samples. Got "
            f"{N}, {u.shape[0]}, {x_next.shape[0]}, {y.shape[0]}."
        )
    if N < n + u.shape[1]:
        raise ValueError(f"x must hold at least n + m = {n + u.shape[1]} samples. Got {N}.")
    Z = torch.cat([x, u], 1).double()
    AB = torch.linalg.lstsq(Z, x_next.double()).solution.T  # (n, n + m)
    C = torch.linalg.lstsq(x.double(), y.double()).solution.T  # (p, n)
    return LinearModel(A=AB[:, :n].contiguous(), B=AB[:, n:].contiguous(), C=C.contiguous(),
                       dt=dt)


def fixed_wing_model(dt: float = 0.05) -> LinearModel:
    """Fixed-wing stick (roll, pitch) to (bank, roll rate, height, climb rate), CanyonRun F-16.

    Identified from JSBSim flights by :mod:`~guardian_policy.coop.identify_fixed_wing`
    (its JSON, ``guardian_policy/coop/models/fixed_wing_f16.json``, records the seeds and the
    held-out prediction errors). ``C`` picks ``y = (bank, height)``, the outputs the QP keeps
    inside the canyon's safe set.

    Raises:
        ValueError: ``dt`` differs from the control period the model was identified at.
    """
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parent / "models" / "fixed_wing_f16.json"
    data = json.loads(path.read_text())
    if abs(float(dt) - float(data["dt"])) > 1e-9:
        raise ValueError(f"dt must be {data['dt']} s, the period the model was identified at. Got {dt}. "
                         "Identify another with python -m guardian_policy.coop.identify_fixed_wing.")
    t = {k: torch.tensor(data[k], dtype=torch.float64) for k in ("A", "B", "C")}
    return LinearModel(A=t["A"], B=t["B"], C=t["C"], dt=float(data["dt"]))


def quadrotor_velocity_model(dt: float) -> LinearModel:
    """Hook: quadrotor velocity commands to position (ForestTarget, RotorPy).

    Not available until the ForestTarget environment exists. A first-order velocity loop
    ``v_{k+1} = a v_k + (1 - a) v_cmd`` with ``a`` identified by ``fit_linear_model`` is the
    expected structure.

    Raises:
        NotImplementedError: always, for now.
    """
    raise NotImplementedError(
        "quadrotor_velocity_model needs the ForestTarget environment to identify it from; "
        "see guardian_policy.coop.linear_models for the procedure (fit_linear_model)."
    )
