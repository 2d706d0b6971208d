"""SharedAutonomyPolicy: guardian + pilot attention + intervention switch + cooperative QP.

One control step (sequential mode, one step per call, as a TorchRL policy; recurrent mode,
``set_recurrent_mode(True)``, steps through the last batch dimension, time, the same way):

1. the guardian ``f_G`` proposes ``u_G`` and its saliency center ``d_G``;
2. the attention source gives the pilot's center ``d_R`` (gaze or ``f_R``'s saliency);
3. the switch decides ``I`` from ``||d_R - d_G||`` (mismatch means intervention);
4. the cooperative QP returns the applied ``u`` from ``u_R``, ``u_G`` and ``I``.

Safe fallbacks, decided per batch entry and per step:

- the pilot's command is missing, NaN/inf or outside the action bounds: the guardian takes
  over that step (``I = 1`` and ``u_R := u_G``); ``"pilot_fallback"`` is set;
- the guardian is unusable (a NaN/inf action, a NaN/inf saliency, which VisualBackProp
  writes for non-finite activations, or a non-finite incoming recurrent state, which is
  then restarted from zeros): the pilot's command is held (``I = 0`` and ``u_G := u_R``);
  ``"guardian_fallback"`` is set;
- both at once: the neutral command, the middle of the action bounds, with both flags set
  (``I = 1``).

A guardian saliency with no mass (no center) is read as the image center, so the switch
still compares something. The pilot's attention is unknown where the attention source
says so or where its ``"pilot_attention_age"`` exceeds the switch's ``max_stale_s``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Unbounded
from torchrl.envs.transforms import TensorDictPrimer
from torchrl.modules import set_recurrent_mode

from guardian_policy.coop.attention_sources import restart_lost_state
from guardian_policy.coop.decision import Decider, DecisionInputs, restart_carry
from guardian_policy.coop.qp_layer import CooperativeQP
from guardian_policy.coop.switch import InterventionSwitch, pilot_attention
from guardian_policy.keys import (
    ACTION_KEY,
    CENTER_KEY,
    DISTANCE_KEY,
    FALLBACK_KEY,
    GATE_CARRY_PREFIX,
    GUARDIAN_ACTION_KEY,
    GUARDIAN_FALLBACK_KEY,
    INTERVENTION_KEY,
    IS_INIT_KEY,
    PILOT_ACTION_KEY,
    PILOT_AGE_KEY,
    PILOT_CENTER_KEY,
    PILOT_STATE_KEY,
    PILOT_VALID_KEY,
    QP_STATE_KEY,
    QP_STATUS_KEY,
    REASON_KEY,
    RECURRENT_STATE_KEY,
    SALIENCY_KEY,
    SWITCH_CARRY_PREFIX,
)
from guardian_policy.policies.modeling_guardian import GuardianPolicy
from guardian_policy.policies.recurrent import resolve_recurrent_mode
from guardian_policy.utils.checks import finite_rows


class DecisionState(torch.nn.Module):
    """The switch's and gate's per-flight states, ``(*B, 1)`` each, as one primer's owner.

    It holds no parameters: it exists so that the decision states have a module whose
    :meth:`make_tensordict_primer` names them, as the guardian's names its recurrent state.

    Args:
        specs: key -> dtype of each state.
    """

    def __init__(self, specs: dict[str, torch.dtype]) -> None:
        super().__init__()
        self.specs = dict(specs)

    def make_tensordict_primer(self):
        """A ``TensorDictPrimer`` of a ``(1,)`` zero for each key of :attr:`specs`."""
        return TensorDictPrimer({k: Unbounded(shape=(1,), dtype=d) for k, d in self.specs.items()},
                                expand_specs=True)


class SharedAutonomyPolicy(TensorDictModuleBase):
    """The paper's air-guardian as one TensorDict module.

    Keys (``*B`` is the tensordict's batch; in recurrent mode its last dimension is time
    ``T``):

    ===============================  =============  ============================================
    key                              shape          meaning
    ===============================  =============  ============================================
    guardian observation key (in)    (*B, C, H, W)  image both pilot and guardian see
    ``"pilot_action"`` (in)          (*B, m)        ``u_R``; missing/NaN/out of range: fallback
    ``"pilot_gaze"`` etc. (in)                      what the attention source reads
    ``"pilot_gaze_age"`` (in)        (*B,)          seconds since the gaze sample; above the
                                                    switch's ``max_stale_s``: guardian
    ``"qp_state"`` (in)              (*B, n)        ``x0`` when the QP has a model
    ``"is_init"`` (in)               (*B, 1) bool   a flight starts: every state below restarts
    ``"recurrent_state"`` (in)       (*B, S)        the guardian's state (zeros where missing)
    ``"pilot_recurrent_state"`` (in) (*B, S_R)      ``f_R``'s, with :class:`SaliencyAttention`
    ``"switch_intervention"`` (in)   (*B, 1) f32    the switch's last decision ``I``
    ``"switch_dwell_left"`` (in)     (*B, 1) int64  steps a flip is still blocked by the dwell
    ``"switch_stale_steps"`` (in)    (*B, 1) int64  steps of missing pilot attention so far
    ``"gate_<name>"`` (in)           (*B, 1)        a baseline gate's carry (its ``CARRY_SPEC``:
                                                    ``"gate_on"``, ``"gate_dwell_left"``)
    ``"action"`` (out)               (*B, m)        applied control ``u``
    ``"guardian_action"`` (out)      (*B, m)        ``u_G``
    ``"intervention"`` (out)         (*B,)          ``I`` in [0, 1]
    ``"attention_distance"`` (out)   (*B,)          ``||d_R - d_G||`` (NaN: pilot attention unknown)
    ``"pilot_fallback"`` (out)       (*B,) bool     the guardian flew because ``u_R`` was unusable
    ``"guardian_fallback"`` (out)    (*B,) bool     ``u_G`` or its saliency was unusable: the pilot's
                                                    command was held
    ``"switch_reason"`` (out)        (*B,) int64    the switch's :class:`~guardian_policy.coop.SwitchReason`
    ``"qp_status"`` (out)            (*B,) fields   :class:`~guardian_policy.coop.QPStatus`
    ``("next", <state key>)`` (out)  as the input   every state above after the step
    ===============================  =============  ============================================

    plus the guardian's ``"saliency"`` and ``"attention_center"`` and the attention source's
    outputs. ``"guardian_action"`` is what the guardian proposed, NaN included; ``"action"``
    is always finite (see the module's fallbacks).

    The state keys (:attr:`carried_keys`) follow TorchRL's recurrent conventions: read from
    the input, written to ``("next", key)``, the start state (zeros) where missing or where
    ``"is_init"`` is True, and built env-side by the primers of the modules that own them,
    one per key: the guardian's ``"recurrent_state"``, ``f_R``'s ``"pilot_recurrent_state"``
    (with :class:`SaliencyAttention`) and :attr:`decision_state`'s switch and gate states;
    ``torchrl.modules.utils.get_primers_from_module(policy)`` collects them (as
    :func:`~guardian_policy.envs.torchrl_env` does). The module
    itself keeps no per-flight state, so any batch size works at any call and a collector
    (``SyncDataCollector``, ``ParallelEnv``) carries everything through ``step_mdp``.

    In recurrent mode (``torchrl.modules.set_recurrent_mode(True)``) the tensordict is
    ``(*B, T)``: the states at ``t = 0`` are read, then carried from step to step internally
    (restarting where ``"is_init"`` is True), and every output, ``("next", key)`` included,
    gets the time dimension; the result equals stepping the ``T`` steps one by one.

    Raises:
        ValueError: an empty batch, ``"pilot_action"`` not shaped ``(*B, m)``, a state of the
            wrong size, or recurrent mode without a time dimension.
        RuntimeError: recurrent mode with a gate that reads the env's info
            (:class:`~guardian_policy.coop.gates.ObstacleTimeToCollisionGate`: one ``observe``
            per step).

    Args:
        guardian: the guardian ``f_G``.
        attention: a :class:`GazeAttention` or :class:`SaliencyAttention` (any module writing
            ``"pilot_attention_center"`` and ``"pilot_attention_valid"``).
        switch: the :class:`InterventionSwitch`; its ``max_stale_s`` also says when the
            pilot's attention counts as known for ``"attention_distance"``.
        qp: the :class:`CooperativeQP`.
        gate: a baseline gate (:mod:`guardian_policy.coop.gates`, or any
            :class:`~guardian_policy.coop.decision.Decider`) that decides ``I`` in the
            switch's place; None: the switch, the paper's attention-gated intervention. The
            policy asks exactly one of them, :attr:`decider`, and carries its state under
            ``"switch_<name>"`` (the switch) or ``"gate_<name>"`` (a gate).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from guardian_policy.coop import CooperativeQP, GazeAttention, InterventionSwitch
        >>> from guardian_policy.policies import GuardianConfig, GuardianPolicy
        >>> qp = CooperativeQP(5, Q_h=torch.ones(2), Q_G=4 * torch.ones(2),
        ...                    u_min=-torch.ones(2), u_max=torch.ones(2))
        >>> policy = SharedAutonomyPolicy(GuardianPolicy(GuardianConfig()), GazeAttention(),
        ...                               InterventionSwitch(), qp)
        >>> td = TensorDict({"observation": torch.rand(3, 3, 19, 33), "pilot_action": torch.zeros(3, 2),
        ...                  "pilot_gaze": torch.tensor([0.5, 0.5, 1.0]).expand(3, 3)}, [3])
        >>> policy(td)["next", "switch_dwell_left"].shape
        torch.Size([3, 1])
    """

    def __init__(self, guardian: GuardianPolicy, attention: TensorDictModuleBase,
                 switch: InterventionSwitch, qp: CooperativeQP, gate: object | None = None) -> None:
        super().__init__()
        if not isinstance(guardian, GuardianPolicy):
            raise TypeError(f"guardian must be a GuardianPolicy. Got {type(guardian).__name__}.")
        if not guardian.write_saliency:
            raise ValueError("guardian must compute its saliency (write_saliency=True) to be compared.")
        if not isinstance(switch, InterventionSwitch):
            raise TypeError(f"switch must be an InterventionSwitch. Got {type(switch).__name__}.")
        if not isinstance(qp, CooperativeQP):
            raise TypeError(f"qp must be a CooperativeQP. Got {type(qp).__name__}.")
        if qp.m != guardian.config.action_dim:
            raise ValueError(f"qp must have m = guardian action_dim = {guardian.config.action_dim}. Got m = {qp.m}.")
        if gate is not None and not (isinstance(gate, Decider) and isinstance(gate.CARRY_SPEC, dict)):
            raise TypeError(f"gate must be a Decider: CARRY_SPEC and decide(inputs, carry) -> Decision "
                            f"(see guardian_policy.coop.decision). Got {type(gate).__name__}.")
        self.guardian, self.attention, self.switch, self.qp, self.gate = guardian, attention, switch, qp, gate
        self.decider: Decider = switch if gate is None else gate
        """Who decides ``I``: the gate where given, else the switch."""
        cfg = guardian.config
        self.register_buffer("u_low", torch.tensor(cfg.action_low), persistent=False)
        self.register_buffer("u_high", torch.tensor(cfg.action_high), persistent=False)
        spec = self.decider.CARRY_SPEC
        prefix = SWITCH_CARRY_PREFIX if gate is None else GATE_CARRY_PREFIX
        self._decider_keys = {name: prefix + name for name in spec}
        """The decider's carry entry name -> its (*B, 1) key."""
        self.decision_state = DecisionState({k: spec[n] for n, k in self._decider_keys.items()})
        pilot_state = [PILOT_STATE_KEY] if PILOT_STATE_KEY in attention.in_keys else []
        self.carried_keys: list[str] = [RECURRENT_STATE_KEY, *pilot_state, *self.decision_state.specs]
        """Every state key the policy reads and writes to ``("next", key)``."""
        own = [cfg.observation_key, *([cfg.state_key] if cfg.state_indices else []), RECURRENT_STATE_KEY, IS_INIT_KEY]
        self.in_keys = [*own, PILOT_ACTION_KEY, *[k for k in attention.in_keys if k not in own],
                        *self.decision_state.specs, *([QP_STATE_KEY] if qp.has_model else [])]
        self.out_keys = [ACTION_KEY, GUARDIAN_ACTION_KEY, INTERVENTION_KEY, DISTANCE_KEY,
                         FALLBACK_KEY, GUARDIAN_FALLBACK_KEY, REASON_KEY, QP_STATUS_KEY,
                         *guardian.out_keys[1:], *attention.out_keys,
                         *[("next", k) for k in self.decision_state.specs]]

    def carry_over(self, tensordict: TensorDictBase) -> TensorDict:
        """The next step's input from this step's output, as TorchRL's ``step_mdp`` makes it
        for the state keys: each ``("next", key)`` of :attr:`carried_keys` as ``key``, and
        ``"is_init"`` False.

        Args:
            tensordict: what :meth:`forward` returned, batch ``(*B)``.

        Returns:
            a new ``(*B)`` tensordict holding only the states (and ``"is_init"``).
        """
        shape = tensordict.batch_size
        nxt = tensordict.get("next", None)
        out = (TensorDict({}, shape, device=tensordict.device) if nxt is None
               else nxt.select(*self.carried_keys, strict=False))
        return out.set(IS_INIT_KEY, torch.zeros(*shape, 1, dtype=torch.bool, device=tensordict.device))

    def _pilot_action(self, tensordict: TensorDictBase, shape: tuple[int, ...], like: torch.Tensor
                      ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """``u_R`` (N, m) and where it is usable (N,) bool; ``(None, None)`` when missing."""
        u_R = tensordict.get(PILOT_ACTION_KEY, None)
        if u_R is None:
            return None, None
        n, m = like.shape
        if tuple(u_R.shape) != (n, m):
            raise ValueError(f"pilot_action must have shape (*batch, m) = {(*shape, m)}. "
                             f"Got shape {(*shape, *u_R.shape[1:])}.")
        if u_R.is_complex():
            raise TypeError(f"pilot_action must be real. Got {u_R.dtype}.")
        u_R = u_R.to(like.dtype)
        tol = 1e-6
        ok = finite_rows(u_R, 1) & (u_R >= self.u_low - tol).all(-1) & (u_R <= self.u_high + tol).all(-1)
        return u_R.clamp(self.u_low, self.u_high), ok

    def _guardian_usable(self, td: TensorDictBase, u_G: torch.Tensor, lost: torch.Tensor | None) -> torch.Tensor:
        """(N,) bool: a finite action and saliency, from a state that was not lost."""
        ok = finite_rows(u_G, 1) & finite_rows(td.get(SALIENCY_KEY), 1)
        return ok if lost is None else ok & ~lost

    def _read_carry(self, td: TensorDictBase, restart: torch.Tensor | None, float_dtype: torch.dtype
                    ) -> dict[str, torch.Tensor] | None:
        """The decider's carry as (N,) tensors (floating entries in ``float_dtype``, the
        centers' dtype a held soft decision is compared in), the start where missing or where
        ``restart`` (N,) is True; None when every key is missing (all start)."""
        n = td.shape[0]
        values = {name: td.get(key, None) for name, key in self._decider_keys.items()}
        if all(v is None for v in values.values()):
            return None
        carry = {}
        for name, key in self._decider_keys.items():
            dtype = self.decision_state.specs[key]
            dtype = float_dtype if dtype.is_floating_point else dtype
            v = values[name]
            if v is None:
                carry[name] = torch.zeros(n, dtype=dtype, device=self.u_low.device)
                continue
            if v.numel() != n:
                raise ValueError(f"{key} must have shape (*batch, 1), one entry a flight "
                                 f"(decision_state.make_tensordict_primer() builds it). Got shape {tuple(v.shape)}.")
            carry[name] = v.reshape(n).to(dtype)
        return carry if restart is None else restart_carry(carry, restart)

    def _write_carry(self, td: TensorDictBase, carry: dict[str, torch.Tensor]) -> None:
        nxt = td.get("next")  # the guardian's next state made it
        for name, key in self._decider_keys.items():
            nxt.set(key, carry[name].to(self.decision_state.specs[key]).unsqueeze(-1))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if resolve_recurrent_mode(None):
            return self._forward_sequence(tensordict)
        return self._step(tensordict)

    def _forward_sequence(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Recurrent mode: step through time (the last batch dimension), carrying the states."""
        shape = tensordict.batch_size
        if len(shape) == 0:
            raise ValueError("In recurrent mode the tensordict must have a time dimension: batch_size "
                             f"must be (*batch, T). Got batch_size {tuple(shape)}.")
        if callable(getattr(self.gate, "observe", None)):
            raise RuntimeError(f"gate {type(self.gate).__name__} reads the env's info once per step "
                               "(observe): run the policy step by step, outside set_recurrent_mode(True).")
        dim = len(shape) - 1
        steps: list[TensorDictBase] = []
        with set_recurrent_mode(False):
            for t in range(shape[-1]):
                td_t = tensordict[..., t]
                if steps:
                    prev = steps[-1]
                    for key in self.carried_keys:
                        value = prev.get(("next", key), None)
                        if value is not None:
                            td_t.set(key, value)
                steps.append(self._step(td_t))
        # the input states stay as they came; the steps' own are in their "next"
        tensordict.update(torch.stack([s.exclude(*self.carried_keys) for s in steps], dim))
        return tensordict

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One control step on a ``(*B)`` tensordict (the module's docstring)."""
        shape = tensordict.batch_size
        if shape.numel() == 0:
            raise ValueError(f"tensordict must hold at least one flight (a non-empty batch). "
                             f"Got batch size {tuple(shape)}.")
        td = tensordict.reshape(-1) if len(shape) else tensordict.unsqueeze(0)
        lost = restart_lost_state(td)
        self.guardian(td)
        u_G = td.get(ACTION_KEY)
        td.set(GUARDIAN_ACTION_KEY, u_G)
        u_R, pilot_ok = self._pilot_action(td, tuple(shape), u_G)
        guardian_ok = self._guardian_usable(td, u_G, lost)
        self.attention(td)
        c_G = td.get(CENTER_KEY)
        c_G = torch.where(torch.isfinite(c_G), c_G, torch.full_like(c_G, 0.5))
        is_init = td.get(IS_INIT_KEY, None)
        restart = None if is_init is None else is_init.reshape(-1).bool()
        age = td.get(PILOT_AGE_KEY, None)
        age = None if age is None else age.reshape(-1)
        pilot_center, pilot_valid = td.get(PILOT_CENTER_KEY).to(c_G.dtype), td.get(PILOT_VALID_KEY).reshape(-1)
        carry = self._read_carry(td, restart, c_G.dtype)
        cfg = self.guardian.config
        inputs = DecisionInputs(observation=td.get(cfg.observation_key), state=td.get(cfg.state_key, None),
                                pilot_center=pilot_center, guardian_center=c_G, pilot_valid=pilot_valid,
                                pilot_age=age)
        decision = self.decider.decide(inputs, carry)
        distance = decision.distance
        if distance is None:  # a gate decided: the switch's rule still says where attention differs
            _, _, distance = pilot_attention(pilot_center, c_G, pilot_valid, age, self.switch.config.max_stale_s)
        self._write_carry(td, decision.carry)
        decided = decision.intervention.to(c_G.dtype).reshape(-1)
        u_G_safe = u_G.detach()
        if u_R is None:
            fallback = torch.ones(td.shape[0], dtype=torch.bool, device=u_G.device)
            u_R = u_G_safe.clone()
        else:
            fallback = ~pilot_ok
            u_R = torch.where(pilot_ok.unsqueeze(-1), u_R, u_G_safe)
        intervention = torch.where(fallback, torch.ones_like(decided), decided)
        guardian_fallback = ~guardian_ok
        any_unusable = bool(guardian_fallback.any())  # one host sync a step, not two
        if any_unusable:
            neutral = ((self.u_low + self.u_high) / 2).to(u_G.dtype).expand_as(u_G)
            # the pilot's command where it is usable, else the neutral stick, for both
            # inputs of the QP so that its answer is that command whatever I is
            held = torch.where(fallback.unsqueeze(-1), neutral, u_R)
            bad = guardian_fallback.unsqueeze(-1)
            u_R = torch.where(bad, held, u_R)
            u_G_safe = torch.where(bad, held, u_G_safe)
            intervention = torch.where(guardian_fallback & ~fallback, torch.zeros_like(intervention),
                                       intervention)
        x0 = td.get(QP_STATE_KEY, None) if self.qp.has_model else None
        # u_G itself where the guardian is usable: gradients reach it through the QP
        result = self.qp(u_R, u_G_safe if any_unusable else u_G,
                         intervention.to(u_G.dtype), x0, return_status=True)
        td.set(PILOT_ACTION_KEY, u_R)
        td.set(ACTION_KEY, result.action)
        td.set(INTERVENTION_KEY, intervention)
        td.set(DISTANCE_KEY, distance)
        td.set(FALLBACK_KEY, fallback)
        td.set(GUARDIAN_FALLBACK_KEY, guardian_fallback)
        td.set(REASON_KEY, decision.reason)
        td.set(QP_STATUS_KEY, TensorDict(result.status._asdict(), td.batch_size))
        out = td.reshape(shape) if len(shape) else td.squeeze(0)
        if out is not tensordict:
            tensordict.update(out)
        return tensordict
