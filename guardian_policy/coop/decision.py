"""Who decides ``I``: one contract for the attention switch and every baseline gate.

A *decider* turns one control step's inputs and its per-flight state, the *carry*, into the
intervention ``I`` and the next carry::

    decision = decider.decide(inputs, carry)    # DecisionInputs, carry or None -> Decision

The paper's :class:`~guardian_policy.coop.switch.InterventionSwitch` decides from where the
pilot and the guardian look; the baseline gates of :mod:`~guardian_policy.coop.gates` from
something else (a time to collision, chance, a constant). Each reads the inputs it needs
and ignores the rest, so :class:`~guardian_policy.coop.SharedAutonomyPolicy` asks exactly
one decider whichever it is.

:class:`DecisionInputs`, all with the batch ``B`` first:

===================  =====================  ============================================
field                shape                  meaning
===================  =====================  ============================================
``observation``      (B, C, H, W) float     the image the guardian sees
``state``            (B, S) float or None   the env's state vector
``pilot_center``     (B, 2) float           ``d_R``; NaN rows: the pilot's attention unknown
``guardian_center``  (B, 2) float           ``d_G``, finite
``pilot_valid``      (B,) bool or None      False where the attention source says unknown
``pilot_age``        (B,) float or None     seconds since the pilot's attention sample
===================  =====================  ============================================

:class:`Decision`: ``intervention`` ``(B,)`` (the observation's float dtype), ``reason``
``(B,)`` int64 (:class:`~guardian_policy.coop.switch.SwitchReason` codes; a gate's decisions
read ``GATE``), ``carry``, and the attention distance where the decider computed one.

The carry is a dict of ``(B,)`` tensors named by the decider's ``CARRY_SPEC`` (name ->
dtype); all zeros, or None, is the start. It is passed in and handed back, so a caller
carries it as it carries a recurrent state (the shared-autonomy policy carries it in the
tensordict), at any batch size.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import torch


class DecisionInputs(NamedTuple):
    """What a decider may read at one control step (the module's table)."""

    observation: torch.Tensor
    state: torch.Tensor | None = None
    pilot_center: torch.Tensor | None = None
    guardian_center: torch.Tensor | None = None
    pilot_valid: torch.Tensor | None = None
    pilot_age: torch.Tensor | None = None


class Decision(NamedTuple):
    """What a decider decided at one control step (the module's docstring); ``distance``
    ``(B,)``, ``||d_R - d_G||`` with NaN where the pilot's attention is unknown, where the
    decider computed it (the switch), else None."""

    intervention: torch.Tensor
    reason: torch.Tensor
    carry: dict[str, torch.Tensor]
    distance: torch.Tensor | None = None


@runtime_checkable
class Decider(Protocol):
    """Who decides ``I`` (the module's contract)."""

    CARRY_SPEC: dict[str, torch.dtype]

    def decide(self, inputs: DecisionInputs, carry: dict[str, torch.Tensor] | None) -> Decision: ...


def initial_carry(spec: dict[str, torch.dtype], batch: int, device: torch.device | str = "cpu",
                  dtypes: dict[str, torch.dtype] | None = None) -> dict[str, torch.Tensor]:
    """The start of a rule whose carry is ``spec``: zeros ``(batch,)`` per entry.

    Args:
        spec: name -> dtype of each per-flight tensor (``SWITCH_CARRY_SPEC``, a gate's
            ``CARRY_SPEC``).
        batch: number of flights ``B``.
        device: where the tensors live.
        dtypes: dtypes that replace the spec's for some names.
    """
    dtypes = {**spec, **(dtypes or {})}
    return {k: torch.zeros(batch, dtype=dtypes[k], device=device) for k in spec}


def restart_carry(carry: dict[str, torch.Tensor], mask: torch.Tensor) -> dict[str, torch.Tensor]:
    """``carry`` with the flights where ``mask`` ``(B,)`` is True back at the start (zeros)."""
    return {k: torch.where(mask.to(v.device), torch.zeros_like(v), v) for k, v in carry.items()}


def check_carry(carry: object, spec: dict[str, torch.dtype], batch: int, what: str) -> None:
    """Raise unless ``carry`` is a dict with exactly ``spec``'s names, each ``(batch,)``.

    Args:
        carry: what a caller handed back.
        spec: name -> dtype of the rule's carry.
        batch: the step's number of flights ``B``.
        what: where a valid carry comes from, for the message.
    """
    if not isinstance(carry, dict) or set(carry) != set(spec):
        got = sorted(carry) if isinstance(carry, dict) else type(carry).__name__
        raise ValueError(f"carry must be a dict with {sorted(spec)} ({what}) or None. Got {got}.")
    for k, v in carry.items():
        if not isinstance(v, torch.Tensor) or tuple(v.shape) != (batch,):
            got = tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__
            raise ValueError(f"carry[{k!r}] must have shape ({batch},), one entry a flight. Got {got}.")
