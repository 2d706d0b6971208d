"""The fine-tuner's networks: the guardian as a TorchRL ``ProbabilisticActor``, the asymmetric
critic, and the teacher-guidance loss.

The actor is the guardian itself with a state-independent exploration scale beside it::

    z      = the guardian's action head output (pre-tanh)       "loc"
    sigma  = exp(log_sigma)  (one per action, learned)           "scale"
    action ~ TanhNormal(z, sigma) on [low, high]                 "action"

TanhNormal's deterministic sample is ``mid + half_width * tanh(z)``, the guardian's own action
(``TanhHead.decode``), so the fine-tuned weights load with ``GuardianPolicy.from_pretrained``
and fly deterministically as the policy the actor's mean was.

The critic reads only ``"privileged_state"`` (:mod:`.finetune_env`): ground truth the guardian
never sees (asymmetric actor-critic). It is a feed-forward MLP: the privileged state is nearly
Markov, so it needs no memory.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator, set_recurrent_mode

from guardian_policy.keys import ACTION_KEY
from guardian_policy.policies.action_heads import masked_mse
from guardian_policy.policies.modeling_guardian import GuardianPolicy
from guardian_policy.training.finetune_config import TEACHER_LOSSES
from guardian_policy.training.finetune_env import PRIVILEGED_KEY, TEACHER_KEY
from guardian_policy.utils.checks import check_real

LOC_KEY = "loc"
SCALE_KEY = "scale"
LOG_PROB_KEY = "action_log_prob"


def guardian_actor(guardian: GuardianPolicy, init_scale: float) -> ProbabilisticActor:
    """The guardian as a stochastic actor (see the module docstring).

    Args:
        guardian: a tanh-head policy built with ``head_output_key="loc", action_key=None``
            (:func:`actor_policy` loads one so).
        init_scale: the exploration noise's initial standard deviation (pre-tanh).

    Returns:
        a ``ProbabilisticActor`` writing ``"action"`` and ``"action_log_prob"`` (and the
        guardian's keys); its ``module[0]`` is ``guardian``.

    Raises:
        ValueError: the guardian's head is not ``tanh`` or it writes no ``"loc"``.
    """
    if guardian.config.action_head != "tanh":
        raise ValueError(f"the fine-tuned policy must have action_head 'tanh' (a TanhNormal is built on "
                         f"it). Got {guardian.config.action_head!r}.")
    if guardian.head_output_key != LOC_KEY or guardian.action_key is not None:
        # the sampled action goes under "action": PPO's re-evaluation of the stored samples
        # must not have the guardian overwrite them with its deterministic one
        raise ValueError(f"the guardian must write its head output to {LOC_KEY!r} and no action "
                         f"(head_output_key={LOC_KEY!r}, action_key=None). Got head_output_key="
                         f"{guardian.head_output_key!r}, action_key={guardian.action_key!r}.")
    check_real("init_scale", init_scale, 0.0, low_open=True)
    scale = TensorDictModule(
        AddStateIndependentNormalScale(guardian.config.action_dim, init_value=math.log(init_scale)),
        in_keys=[LOC_KEY], out_keys=[LOC_KEY, SCALE_KEY])
    low = torch.tensor(guardian.config.action_low, dtype=torch.float32)
    high = torch.tensor(guardian.config.action_high, dtype=torch.float32)
    return ProbabilisticActor(
        TensorDictSequential(guardian, scale),
        in_keys=[LOC_KEY, SCALE_KEY], out_keys=[ACTION_KEY],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high, "tanh_loc": False},
        return_log_prob=True, log_prob_key=LOG_PROB_KEY,
    )


def actor_policy(name_or_path: str) -> GuardianPolicy:
    """The saved policy ``name_or_path`` as the actor's guardian: writing its head output to
    ``"loc"`` and no action, without saliency (``GuardianPolicy.from_pretrained``)."""
    return GuardianPolicy.from_pretrained(name_or_path, head_output_key=LOC_KEY, action_key=None,
                                          write_saliency=False)


def actor_guardian(actor: ProbabilisticActor) -> GuardianPolicy:
    """The :class:`GuardianPolicy` inside an actor of :func:`guardian_actor`."""
    return actor.module[0][0]


def exploration_log_scale(actor: ProbabilisticActor) -> torch.nn.Parameter:
    """``log sigma`` (A,), the learned exploration scale of an actor of :func:`guardian_actor`."""
    return actor.module[0][1].module.state_independent_scale


def privileged_critic(privileged_size: int, hidden: int = 256) -> ValueOperator:
    """``"privileged_state"`` (*B, P) -> ``"state_value"`` (*B, 1): a two-hidden-layer MLP.

    The last layer starts at zero, so the first value targets set its scale.
    """
    if not (isinstance(privileged_size, int) and privileged_size >= 1):
        raise ValueError(f"privileged_size must be a positive integer. Got {privileged_size!r}.")
    net = nn.Sequential(nn.Linear(privileged_size, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                        nn.Linear(hidden, 1))
    nn.init.zeros_(net[-1].weight)
    nn.init.zeros_(net[-1].bias)
    return ValueOperator(net, in_keys=[PRIVILEGED_KEY])


TEACHER_CLAMP = 0.995
"""Labels are clamped to ``+-TEACHER_CLAMP`` x the half-width before ``atanh`` (the expert's
saturated stick, exactly +-1, has no finite pre-tanh value)."""


def teacher_loss(actor: ProbabilisticActor, sequences: TensorDictBase, kind: str = "nll") -> torch.Tensor:
    """The teacher-guidance loss of ``actor`` on (B, T) sequences, in recurrent mode from each
    sequence's stored state, averaged over the frames.

    ``"nll"`` (ADVISOR's imitation term, Weihs et al. 2021): the negative log-likelihood of the
    teacher's action under the actor's distribution, up to the tanh's Jacobian (which does not
    depend on the weights)::

        u* = atanh((clamp(a*) - mid) / half_width)
        L  = mean over frames and actions of  (u* - loc)^2 / (2 sigma^2) + log sigma

    Its gradient in ``loc``, ``(loc - u*) / sigma^2``, has the scale of PPO's, whose gradient
    in ``loc`` also carries ``1 / sigma``'s: an MSE on the action would be outweighed by PPO
    about ``1 / sigma`` times over. ``"mse"``: the mean squared difference of the guardian's
    deterministic action and the label.

    Args:
        actor: from :func:`guardian_actor`.
        sequences: collected frames shaped (B, T) with the guardian's in-keys and ``"teacher_action"``.
        kind: one of :data:`TEACHER_LOSSES`.

    Returns:
        scalar loss (differentiable in the actor's weights).
    """
    if kind not in TEACHER_LOSSES:
        raise ValueError(f"kind must be one of {TEACHER_LOSSES}. Got {kind!r}.")
    guardian = actor_guardian(actor)
    td = sequences.select(*guardian.in_keys, strict=False)
    with set_recurrent_mode(True):
        loc = guardian(td)[LOC_KEY]
    target = sequences[TEACHER_KEY].to(loc.dtype)
    every = torch.ones(loc.shape[:-1], dtype=torch.bool, device=loc.device)
    head = guardian.action_head
    if kind == "mse":
        return masked_mse(head.decode(loc), target, every)
    unit = ((target - head.mid) / head.half_width).clamp(-TEACHER_CLAMP, TEACHER_CLAMP)
    log_sigma = exploration_log_scale(actor)
    nll = 0.5 * ((torch.atanh(unit) - loc) / log_sigma.exp()) ** 2 + log_sigma
    return nll.mean()


def anchor_loss(actor: ProbabilisticActor, reference: GuardianPolicy, sequences: TensorDictBase,
                reference_scale: float) -> torch.Tensor:
    """``KL(pi || pi_0)`` on (B, T) sequences: how far the actor's distribution has moved from
    the policy it started from, in recurrent mode, averaged over frames and actions.

    Both are Gaussians before the tanh (which maps both alike, so the KL is the same after it)::

        pi  = N(loc, sigma)        the actor: its guardian and learned scale
        pi0 = N(loc0, sigma0)      the frozen starting guardian, sigma0 = reference_scale
        KL  = log(sigma0 / sigma) + (sigma^2 + (loc - loc0)^2) / (2 sigma0^2) - 1/2

    A KL penalty towards the supervised policy keeps RL from forgetting what cloning taught
    where the return gives no consistent signal (AlphaStar, Vinyals et al. 2019).

    Args:
        actor: from :func:`guardian_actor`.
        reference: the starting guardian (:func:`actor_policy` of the same weights), frozen.
        sequences: collected frames (B, T) with the guardian's in-keys.
        reference_scale: ``sigma0``, the exploration scale the run started with.

    Returns:
        scalar loss (differentiable in the actor's weights, not the reference's).
    """
    guardian = actor_guardian(actor)
    td = sequences.select(*guardian.in_keys, strict=False)
    with set_recurrent_mode(True):
        loc = guardian(td.clone(False))[LOC_KEY]
        with torch.no_grad():
            loc0 = reference(td.clone(False))[LOC_KEY]
    log_sigma = exploration_log_scale(actor)
    sigma0 = float(reference_scale)
    kl = math.log(sigma0) - log_sigma + (torch.exp(2 * log_sigma) + (loc - loc0) ** 2) / (2 * sigma0 ** 2) - 0.5
    return kl.mean()
