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
climb rate, identified by :mod:`~guardian_policy.sysid.fixed_wing`.
``quadrotor_velocity_model`` (ForestTarget, RotorPy Hummingbird): the env's four velocity
and yaw-rate commands to position offsets, height, velocities, yaw offset and tilt in the
heading frame frozen at the QP step, identified by
:mod:`~guardian_policy.sysid.quadrotor`. Both with the procedure below (shared
parts in :mod:`~guardian_policy.sysid.identification`); their JSON files in
``guardian_policy/coop/models/`` record the command, the seeds and the held-out errors, and
:func:`load_identified_model` reads them.

Identification procedure:

1. Fly the environment with a persistently exciting input at the control period ``dt``
   the policy runs at (fixed wing: the scripted baseline plus a random binary sequence of
   +-25 % of the stick range on each channel; quadrotor: random piecewise-constant
   commands over the whole action range); log ``x_k``, ``u_k``, ``x_{k+1}`` and the
   constrained outputs ``y_k`` around the trim condition.
2. Call ``fit_linear_model(x, u, x_next, y, dt)``: least squares for ``[A B]`` and ``C``
   (``integrators=`` holds the columns of states the dynamics do not depend on, positions
   and headings, at the identity's).
3. Validate on held-out episodes with ``condensing.simulate`` over the QP horizon ``H_p``
   and record the horizon prediction error next to the model (the output bounds of the
   QP should be tightened by that error).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from guardian_policy.utils.checks import check_range, check_tensor

MODELS_DIR = Path(__file__).resolve().parent / "models"
"""The identified models shipped with the package (``<name>.json``, written by
:mod:`guardian_policy.sysid`)."""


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
                     dt: float, integrators: Sequence[int] = ()) -> LinearModel:
    """Least-squares identification of ``A``, ``B``, ``C`` from logged transitions.

    Solves ``min ||x_next - [A B] [x; u]||`` and ``min ||y - C x||`` over all samples.

    Args:
        x: states ``(N, n)``.
        u: inputs ``(N, m)``.
        x_next: next states ``(N, n)``.
        y: outputs at ``x`` ``(N, p)``.
        dt: sampling period of the log in seconds.
        integrators: states on which the dynamics do not depend (positions, a heading
            offset: the physics is invariant to translations and turns): their columns of
            ``A`` are held at the identity's, so that they only integrate, and the other
            columns and ``B`` are fitted to ``x_next - x[:, integrators]`` on those rows.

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
    fixed = sorted({int(i) for i in integrators})
    if any(not 0 <= i < n for i in fixed):
        raise ValueError(f"integrators must be state indices in [0, {n}). Got {list(integrators)}.")
    free = [i for i in range(n) if i not in fixed]
    E = torch.zeros(n, n, dtype=torch.float64)
    E[fixed, fixed] = 1.0
    Z = torch.cat([x[:, free], u], 1).double()
    AB = torch.zeros(n, n + u.shape[1], dtype=torch.float64)
    AB[:, free + list(range(n, n + u.shape[1]))] = torch.linalg.lstsq(
        Z, x_next.double() - x.double() @ E).solution.T  # (n, n - len(fixed) + m)
    AB[:, :n] += E
    C = torch.linalg.lstsq(x.double(), y.double()).solution.T  # (p, n)
    return LinearModel(A=AB[:, :n].contiguous(), B=AB[:, n:].contiguous(), C=C.contiguous(),
                       dt=dt)


def load_identified_model(name: str, dt: float) -> LinearModel:
    """An identified model shipped in ``guardian_policy/coop/models/<name>.json``.

    Raises:
        ValueError: ``dt`` differs from the control period it was identified at (the JSON's
            ``"command"`` says how to identify another).
    """
    path = MODELS_DIR / f"{name}.json"
    data = json.loads(path.read_text())
    if abs(float(dt) - float(data["dt"])) > 1e-9:
        raise ValueError(f"dt must be {data['dt']} s, the period the model was identified at. "
                         f"Got {dt}. Identify another with {data['command'].split(' --')[0]}.")
    t = {k: torch.tensor(data[k], dtype=torch.float64) for k in ("A", "B", "C")}
    return LinearModel(A=t["A"], B=t["B"], C=t["C"], dt=float(data["dt"]))


def fixed_wing_model(dt: float = 0.05) -> LinearModel:
    """Fixed-wing stick (roll, pitch) to (bank, roll rate, height, climb rate), CanyonRun F-16.

    Identified from JSBSim flights by :mod:`~guardian_policy.sysid.fixed_wing`
    (its JSON, ``guardian_policy/coop/models/fixed_wing_f16.json``, records the seeds and the
    held-out prediction errors). ``C`` picks ``y = (bank, height)``, the outputs the QP keeps
    inside the canyon's safe set.

    Raises:
        ValueError: ``dt`` differs from the control period the model was identified at.
    """
    return load_identified_model("fixed_wing_f16", dt)


def quadrotor_velocity_model(dt: float = 0.1) -> LinearModel:
    """Quadrotor velocity commands to position, ForestTarget Hummingbird (RotorPy).

    Identified from ForestTarget-v0 flights (default ``control_rate=10`` Hz, so ``dt =
    0.1`` s) under random piecewise-constant commands by
    :mod:`~guardian_policy.sysid.quadrotor`; its JSON,
    ``guardian_policy/coop/models/quadrotor_hummingbird.json``, records the command, the
    seeds and the held-out figures (one-step R^2 >= 0.98 for offsets, height, velocities
    and yaw; open-loop RMSE over 1 s: 0.06 m forward and right, 0.05 m height, 0.2 m/s
    velocities, 0.06 rad yaw). The frame is the heading frame frozen at the step the QP
    solves at (level, turned by the yaw then, origin at the drone then):

    ======  ==============================================  ================================
    index   state ``x`` (n = 9)                             ``x0`` at a QP step
    ======  ==============================================  ================================
    0       forward offset (m)                              0
    1       right offset (m)                                0
    2       height above the ground (m)                     ``observation["state"][2]``
    3-5     velocity forward, right, up (m/s)               ``observation["state"][3:6]``
    6       yaw offset, turning right positive (rad)        0
    7, 8    roll (right down +), pitch (nose up +) (rad)    ``observation["state"][6:8]``
    ======  ==============================================  ================================

    Input ``u`` (m = 4): the env's action in [-1, 1], forward, right and up velocity and
    yaw rate (right positive), scaled by the env's default ``max_speed`` (3, 1.5, 1.5 m/s)
    and ``max_yaw_rate_deg`` (60). Output ``y = C x`` (p = 3): forward offset, right offset,
    height, the quantities the forest's safety set bounds (trees, ground, ceiling).
    ``guardian_policy.sysid.quadrotor.quadrotor_state(observation)`` builds ``x0``.

    The commands are velocities in the heading frame of the moment, which turns with the
    yaw: the model's frozen frame ignores that rotation (its 1 s error includes it).

    Raises:
        ValueError: ``dt`` differs from 0.1 s, the control period the model was identified at.
    """
    return load_identified_model("quadrotor_hummingbird", dt)
