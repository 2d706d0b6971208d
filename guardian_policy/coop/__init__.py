"""Cooperation layer: the attention-gated intervention switch and the cooperative QP.

``InterventionSwitch`` decides ``I`` from the pilot's and the guardian's attention centers;
``CooperativeQP`` blends ``u_R`` and ``u_G`` under the model's constraints; the linear
models and the condensing helpers feed the QP. ``SharedAutonomyPolicy`` and
``SharedAutonomyWrapper`` run them with a guardian and a pilot; the baseline gates
(:mod:`~guardian_policy.coop.gates`) decide ``I`` in the switch's place, through the same
contract (:mod:`~guardian_policy.coop.decision`).

The QP's solver is the subpackage :mod:`~guardian_policy.coop.solver` (private); the
linear models' offline identification is :mod:`guardian_policy.sysid`.
"""

from guardian_policy.coop.attention_sources import GazeAttention, SaliencyAttention
from guardian_policy.coop.decision import Decider, Decision, DecisionInputs
from guardian_policy.coop.gym_wrapper import SharedAutonomyWrapper
from guardian_policy.coop.linear_models import (
    LinearModel,
    double_integrator,
    fit_linear_model,
    fixed_wing_model,
    quadrotor_velocity_model,
)
from guardian_policy.coop.qp_layer import CooperativeQP, QPResult, QPStatus, default_qp
from guardian_policy.coop.shared_autonomy import SharedAutonomyPolicy
from guardian_policy.coop.solver.condensing import prediction_matrices, simulate
from guardian_policy.coop.switch import (
    InterventionSwitch,
    SwitchConfig,
    SwitchOutput,
    SwitchReason,
    soft_intervention,
)

__all__ = [
    "CooperativeQP",
    "Decider",
    "Decision",
    "DecisionInputs",
    "GazeAttention",
    "SaliencyAttention",
    "SharedAutonomyPolicy",
    "SharedAutonomyWrapper",
    "default_qp",
    "InterventionSwitch",
    "LinearModel",
    "QPResult",
    "QPStatus",
    "SwitchConfig",
    "SwitchOutput",
    "SwitchReason",
    "double_integrator",
    "fit_linear_model",
    "fixed_wing_model",
    "prediction_matrices",
    "quadrotor_velocity_model",
    "simulate",
    "soft_intervention",
]
