"""Attention-gated intervention switch: who flies, from where pilot and guardian look.

The paper's rule, with the meaning its text and experiments give it (its equation has the
two cases swapped): the guardian intervenes, ``I = 1``, when the weighted attention centers
of pilot ``d_R`` and guardian ``d_G`` are further apart than ``d_f``::

    I = 1  if ||d_R - d_G|| > d_f   else 0

Additions that shared control needs (all optional, all per batch element):

- hysteresis: enter guardian control above ``d_on``, give control back below
  ``d_off <= d_on`` (both default to ``d_f``);
- minimum dwell: a decision is held at least ``min_dwell_s`` seconds before it may flip
  (counted in control steps of ``dt``);
- stale or missing pilot attention (gaze dropout, blink, NaN center, ``pilot_valid`` False):
  the last decision is held for at most ``max_stale_s``; after that the guardian
  intervenes, immediately (a stale timeout overrides the dwell). With ``stale="hold"`` the
  last decision is held instead for as long as the attention stays missing or old;
- old pilot attention: where the age of the newest gaze sample is given (``pilot_age``,
  seconds, measured as :mod:`~guardian_policy.pilots.live_gaze` describes) and exceeds
  ``max_stale_s``, the guardian intervenes at once, however valid the sample looks: an eye
  tracker that stopped streaming keeps its last sample, and only its age tells;
- ``d_f = inf``: the distance never hands over, so only missing or old attention does (a
  gate on whether the pilot looks at the scene at all, not on where);
- a soft, differentiable form ``I = sigmoid((d - d_f) / tau)`` (``mode="soft"``), for
  training the cooperative layer; hysteresis and dwell do not apply to it, the stale rule
  does (hold the last soft value, then 1).

The two one-sided forms, ``d_f = inf`` and ``stale="hold"``, separate the two mechanisms
that trigger the paper's switch: the pilot not looking at the scene, and looking elsewhere
in it than the guardian.

Centers are ``(x, y)`` in normalized image coordinates (DESIGN.md), so distances and
thresholds are in image widths/heights.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

import torch

from guardian_policy.attention.centers import attention_distance
from guardian_policy.coop.decision import Decision, DecisionInputs, check_carry, initial_carry
from guardian_policy.utils.checks import check_real, check_tensor, finite_rows

STALE_RULES = ("hand_over", "hold")
"""What :attr:`SwitchConfig.stale` may be."""


class SwitchReason(enum.IntEnum):
    """Why a batch element got its decision this step (``SwitchOutput.reason``)."""

    MATCH = 0  # attention centers close: the pilot flies
    MISMATCH = 1  # attention centers apart: the guardian flies
    DWELL = 2  # a flip was due but the minimum dwell holds the previous decision
    STALE_HOLD = 3  # pilot attention missing (or old, with stale="hold"), last decision held
    STALE_TIMEOUT = 4  # attention missing, or its sample aged, beyond max_stale_s: guardian
    GATE = 5  # a baseline gate decided (coop.gates), not the attention rule


@dataclass
class SwitchConfig:
    """Configuration of ``InterventionSwitch``.

    Attributes:
        d_f: distance threshold ``d_f`` of the paper (normalized image units); ``inf``: the
            distance never hands over (only missing or old attention does).
        d_on: enter guardian control when ``d > d_on`` (default ``d_f``).
        d_off: leave guardian control when ``d < d_off`` (default ``d_on``); ``<= d_on``.
        min_dwell_s: minimum time a decision is held before it may flip, seconds.
        dt: control period, seconds (dwell and staleness are counted in steps of ``dt``).
        max_stale_s: longest time the last decision is held while the pilot's attention is
            missing, seconds, and the largest age of a gaze sample still trusted; after
            that the guardian takes over (with ``stale="hand_over"``). Finite.
        stale: what attention missing longer than ``max_stale_s``, or a sample older than
            that, does: ``"hand_over"`` (the guardian intervenes; the default) or ``"hold"``
            (the last decision stays until the attention is usable again: a switch on the
            attention distance alone).
        tau: temperature of the soft form ``sigmoid((d - d_f) / tau)``.
        mode: ``"hard"`` (0/1 with hysteresis and dwell) or ``"soft"`` (differentiable).
    """

    # rule
    d_f: float = 0.1
    d_on: float | None = None
    d_off: float | None = None
    # timing
    min_dwell_s: float = 0.0
    dt: float = 0.05
    max_stale_s: float = 0.5
    stale: str = "hand_over"
    # soft form
    tau: float = 0.02
    mode: str = "hard"

    def __post_init__(self) -> None:
        self.d_f = check_real("d_f", self.d_f, 0.0, finite=False)
        if self.d_on is None:
            self.d_on = self.d_f
        if self.d_off is None:
            self.d_off = self.d_on
        self.d_on = check_real("d_on", self.d_on, 0.0, finite=False)
        self.d_off = check_real("d_off", self.d_off, 0.0, finite=False)
        if self.d_off > self.d_on:
            raise ValueError(f"d_off must be <= d_on. Got d_off={self.d_off}, d_on={self.d_on}.")
        self.min_dwell_s = check_real("min_dwell_s", self.min_dwell_s, 0.0)
        self.dt = check_real("dt", self.dt, 0.0, low_open=True)
        self.max_stale_s = check_real("max_stale_s", self.max_stale_s, 0.0)
        if self.stale not in STALE_RULES:
            raise ValueError(f"stale must be one of {', '.join(map(repr, STALE_RULES))}. Got {self.stale!r}.")
        self.tau = check_real("tau", self.tau, 0.0, low_open=True)
        if self.mode not in ("hard", "soft"):
            raise ValueError(f"mode must be one of 'hard', 'soft'. Got {self.mode!r}.")

    @property
    def dwell_steps(self) -> int:
        """Minimum dwell in control steps."""
        return math.ceil(self.min_dwell_s / self.dt - 1e-9)

    @property
    def stale_steps(self) -> int:
        """Longest run of missing-attention steps that still holds the last decision."""
        return math.floor(self.max_stale_s / self.dt + 1e-9)


class SwitchOutput(NamedTuple):
    """One step of the switch, all ``(B,)``.

    Attributes:
        intervention: ``I`` as float (0/1 in hard mode, (0, 1) in soft mode).
        distance: ``||d_R - d_G||``; NaN where the pilot's attention is missing.
        stale: the pilot's attention was missing this step.
        reason: ``SwitchReason`` codes (int64).
        carry: the switch's state after this step, for the next (``InterventionSwitch``'s
            table; ``(B,)`` tensors).
    """

    intervention: torch.Tensor
    distance: torch.Tensor
    stale: torch.Tensor
    reason: torch.Tensor
    carry: dict[str, torch.Tensor]


def soft_intervention(distance: torch.Tensor, d_f: float, tau: float) -> torch.Tensor:
    """Soft, differentiable intervention ``sigmoid((d - d_f) / tau)``."""
    return torch.sigmoid((distance - d_f) / tau)


#: The switch's per-flight carry (name -> dtype); all zeros is the start: pilot in control,
#: free to switch, attention fresh. ``InterventionSwitch`` keys its carry dicts so.
SWITCH_CARRY_SPEC: dict[str, torch.dtype] = {
    "intervention": torch.float32,
    "dwell_left": torch.int64,
    "stale_steps": torch.int64,
}


class InterventionSwitch:
    """Batched intervention switch; its per-flight state (the carry) is passed in and handed back.

    The switch holds no state between calls: each :meth:`step` takes the carry the last
    one returned (``SwitchOutput.carry``) and returns the next, so a caller carries it as
    it carries a recurrent state (:class:`~guardian_policy.coop.SharedAutonomyPolicy`
    carries it in the tensordict), at any batch size and with no reset to call.

    Carry (``SwitchOutput.carry``, a dict of ``(B,)`` tensors; all zeros, or ``None``, is the
    start). :class:`~guardian_policy.coop.SharedAutonomyPolicy` carries entry ``name`` under
    the key ``"switch_<name>"``, shaped ``(*B, 1)``, and writes the next to ``("next", key)``:

    ==================  ==============  ==================================================
    name                dtype           meaning
    ==================  ==============  ==================================================
    ``"intervention"``  float (float32  the last decision ``I`` (the soft value in soft
                        in the policy)  mode): what a held decision holds
    ``"dwell_left"``    int64           further steps on which a flip is still blocked by
                                        the minimum dwell (0: free to switch)
    ``"stale_steps"``   int64           consecutive steps of missing pilot attention
    ==================  ==============  ==================================================

    Args:
        config: a ``SwitchConfig`` (defaults if None).

    Examples:
        >>> import torch
        >>> sw = InterventionSwitch(SwitchConfig(d_f=0.1))
        >>> out = sw.step(torch.tensor([[0.5, 0.5], [0.1, 0.1]]), torch.full((2, 2), 0.5))
        >>> out.intervention.tolist()
        [0.0, 1.0]
        >>> sw.step(torch.full((2, 2), 0.5), torch.full((2, 2), 0.5), carry=out.carry).reason.tolist()
        [0, 0]
    """

    CARRY_SPEC = SWITCH_CARRY_SPEC

    def __init__(self, config: SwitchConfig | None = None) -> None:
        if config is not None and not isinstance(config, SwitchConfig):
            raise TypeError(f"config must be a SwitchConfig or None. Got {type(config).__name__}.")
        self.config = config or SwitchConfig()

    def step(self, pilot_center: torch.Tensor, guardian_center: torch.Tensor,
             pilot_valid: torch.Tensor | None = None,
             pilot_age: torch.Tensor | None = None,
             carry: dict[str, torch.Tensor] | None = None) -> SwitchOutput:
        """Advance one control step.

        Args:
            pilot_center: ``d_R`` ``(B, 2)``; NaN rows mean missing attention.
            guardian_center: ``d_G`` ``(B, 2)``, finite.
            pilot_valid: optional ``(B,)`` bool, False where the pilot's attention is
                invalid (eye tracker lost the gaze, ...).
            pilot_age: optional ``(B,)`` seconds since the pilot's attention sample was
                taken; above ``max_stale_s`` (or NaN: unknown) the guardian takes over
                this step (``stale="hold"``: the last decision is held). None: every sample
                is fresh.
            carry: the previous step's ``SwitchOutput.carry`` (``(B,)`` tensors, see the
                class's table); None: every flight starts.

        Returns:
            A ``SwitchOutput`` whose ``carry`` goes to the next step; ``intervention`` keeps
            the gradient of the centers in soft mode.
        """
        valid, too_old, distance = pilot_attention(pilot_center, guardian_center, pilot_valid, pilot_age,
                                                   self.config.max_stale_s)
        B = pilot_center.shape[0]
        if carry is None:
            carry = initial_carry(SWITCH_CARRY_SPEC, B, pilot_center.device,
                                  {"intervention": pilot_center.dtype})
        else:
            check_carry(carry, SWITCH_CARRY_SPEC, B, "a SwitchOutput.carry")
        cfg = self.config
        d = torch.where(valid, distance, torch.zeros_like(distance))  # 0 where invalid, masked below
        stale_steps = torch.where(valid, torch.zeros_like(carry["stale_steps"]), carry["stale_steps"] + 1)
        timeout = stale_steps > cfg.stale_steps
        if too_old is not None:
            timeout = timeout | too_old
        if cfg.stale == "hold":
            timeout = torch.zeros_like(timeout)
        hold = ~valid & ~timeout
        prev = carry["intervention"].detach()
        one = torch.ones_like(prev)
        dwell_left = carry["dwell_left"]
        if cfg.mode == "soft":
            I_valid = soft_intervention(d, cfg.d_f, cfg.tau)
            I = torch.where(valid, I_valid, torch.where(timeout, one, prev))
            reason = torch.where(I_valid > 0.5, SwitchReason.MISMATCH, SwitchReason.MATCH)
            carried = I.detach()
        else:
            on = prev > 0.5
            # Hysteresis: the threshold depends on who flies now.
            want = torch.where(on, ~(d < cfg.d_off), d > cfg.d_on)
            want = torch.where(valid, want, torch.where(timeout, True, on))
            blocked = (want != on) & (dwell_left > 0) & ~timeout
            new_on = torch.where(blocked, on, want)
            # a flip starts a new dwell: blocked for the dwell_steps - 1 steps after it
            dwell_left = torch.where(new_on != on, torch.full_like(dwell_left, max(cfg.dwell_steps - 1, 0)),
                                     (dwell_left - 1).clamp_min(0))
            I = new_on.to(prev.dtype)
            reason = torch.where(new_on, SwitchReason.MISMATCH, SwitchReason.MATCH)
            reason = torch.where(blocked, SwitchReason.DWELL, reason)
            carried = I
        reason = torch.where(hold, SwitchReason.STALE_HOLD, reason)
        reason = torch.where(timeout, SwitchReason.STALE_TIMEOUT, reason).to(torch.int64)
        nxt = {"intervention": carried, "dwell_left": dwell_left, "stale_steps": stale_steps}
        return SwitchOutput(intervention=I, distance=distance, stale=~valid, reason=reason, carry=nxt)

    __call__ = step

    def decide(self, inputs: DecisionInputs, carry: dict[str, torch.Tensor] | None) -> Decision:
        """:meth:`step` as a :class:`~guardian_policy.coop.decision.Decider`: from the inputs'
        centers, validity and age (the observation and state are not read)."""
        if inputs.pilot_center is None or inputs.guardian_center is None:
            raise ValueError("inputs must hold pilot_center and guardian_center: the switch decides from them.")
        out = self.step(inputs.pilot_center, inputs.guardian_center, inputs.pilot_valid, inputs.pilot_age, carry)
        return Decision(out.intervention, out.reason, out.carry, out.distance)


def pilot_attention(pilot_center: torch.Tensor, guardian_center: torch.Tensor,
                    pilot_valid: torch.Tensor | None, pilot_age: torch.Tensor | None, max_stale_s: float
                    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """Where the pilot's attention is known this step, and its distance from the guardian's.

    Known: a finite center, ``pilot_valid`` (where given) and an age of at most
    ``max_stale_s`` (where given; NaN: unknown).

    Args:
        pilot_center: ``d_R`` ``(B, 2)``; NaN rows mean missing attention.
        guardian_center: ``d_G`` ``(B, 2)``, finite.
        pilot_valid: ``(B,)`` bool or None.
        pilot_age: ``(B,)`` seconds or None.
        max_stale_s: the oldest usable sample (s).

    Returns:
        ``(valid (B,) bool, too_old (B,) bool or None without ages, distance (B,))``, the
        distance ``||d_R - d_G||`` NaN where the attention is unknown.
    """
    check_tensor("pilot_center", pilot_center, ndim=2, shape=(2,), finite=False)
    check_tensor("guardian_center", guardian_center, ndim=2, shape=(2,))
    B = pilot_center.shape[0]
    if guardian_center.shape[0] != B:
        raise ValueError(f"guardian_center must have shape ({B}, 2). "
                         f"Got shape {tuple(guardian_center.shape)}.")
    valid = finite_rows(pilot_center, 1)
    if pilot_valid is not None:
        check_tensor("pilot_valid", pilot_valid, ndim=1, floating=False)
        if pilot_valid.dtype != torch.bool or pilot_valid.shape[0] != B:
            raise ValueError(f"pilot_valid must be a bool tensor of shape ({B},). "
                             f"Got {pilot_valid.dtype} of shape {tuple(pilot_valid.shape)}.")
        valid = valid & pilot_valid.to(valid.device)
    too_old = None
    if pilot_age is not None:
        check_tensor("pilot_age", pilot_age, ndim=1, finite=False)
        if pilot_age.shape[0] != B:
            raise ValueError(f"pilot_age must have shape ({B},). Got shape {tuple(pilot_age.shape)}.")
        # NaN compares False: an unknown age is as untrustworthy as an old one; the slack
        # absorbs the rounding of ages computed from sums of dt
        too_old = ~(pilot_age.to(valid.device) <= max_stale_s + 1e-9)
        valid = valid & ~too_old
    safe_R = torch.where(valid.unsqueeze(-1), pilot_center, guardian_center)
    d = attention_distance(safe_R, guardian_center)
    return valid, too_old, torch.where(valid, d, torch.full_like(d, float("nan")))
