"""Where the pilot looks, as TensorDict modules the shared-autonomy policy can compose.

Both sources write ``"pilot_attention_center"`` ``(*B, 2)`` (normalized (x, y), NaN when
unknown) and ``"pilot_attention_valid"`` ``(*B,)`` bool, so the switch can handle dropouts:

- :class:`GazeAttention`: measured or simulated gaze, ``"pilot_gaze"`` ``(*B, 3)`` =
  (x, y, valid) in observation coordinates, and optionally ``"pilot_gaze_age"`` ``(*B,)``,
  the seconds since that sample was taken; it writes the age on as
  ``"pilot_attention_age"``, which the switch compares with ``max_stale_s``;
- :class:`SaliencyAttention`: the VisualBackProp center of a network trained to imitate
  the pilot (``f_R``), run on the same observation with its own recurrent state.

Ages, one rule for every gaze source: the age is ``t - sample.t`` where ``t`` is the time
the control loop asked for the sample and ``sample.t`` its time on the same clock
(:mod:`guardian_policy.pilots.live_gaze` maps a tracker's clock onto the caller's).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from guardian_policy.keys import (
    CENTER_KEY,
    IS_INIT_KEY,
    PILOT_AGE_KEY,
    PILOT_CENTER_KEY,
    PILOT_GAZE_AGE_KEY,
    PILOT_GAZE_KEY,
    PILOT_SALIENCY_KEY,
    PILOT_STATE_KEY,
    PILOT_VALID_KEY,
    RECURRENT_STATE_KEY,
    SALIENCY_KEY,
)
from guardian_policy.policies.modeling_guardian import GuardianPolicy
from guardian_policy.policies.recurrent import NestedKey
from guardian_policy.utils.checks import finite_rows


def restart_lost_state(tensordict: TensorDictBase, key: NestedKey = RECURRENT_STATE_KEY) -> torch.Tensor | None:
    """Replace non-finite rows of the recurrent state ``(*B, S)`` under ``key`` by the start
    state (zeros).

    A network whose state went NaN would refuse every later step; restarting it lets it
    recover if its weights are sound. Returns the ``(*B,)`` mask of the rows replaced, None
    where the tensordict holds no state. The caller treats those rows' outputs of this step
    as unusable.
    """
    state = tensordict.get(key, None)
    if state is None or not state.is_floating_point():
        return None
    lost = ~finite_rows(state, len(tensordict.batch_size))
    if bool(lost.any()):
        tensordict.set(key, torch.where(lost.unsqueeze(-1), torch.zeros_like(state), state))
    return lost


class GazeAttention(TensorDictModuleBase):
    """Gaze samples -> pilot attention center and validity.

    A sample is valid when its flag is set and (x, y) is finite and inside [0, 1]^2;
    anything else (blink, dropout, looking off the display) is "attention unknown".

    ``"pilot_attention_age"`` ``(*B,)`` is the sample's age in seconds: ``"pilot_gaze_age"``
    where given (negative ages, a clock correction's jitter, read as 0; NaN stays NaN:
    unknown), else 0 (the sample is taken to be fresh).

    Args:
        gaze_key: where the (x, y, valid) samples are.
        age_key: where their ages are.
    """

    def __init__(self, gaze_key: str = PILOT_GAZE_KEY, age_key: str = PILOT_GAZE_AGE_KEY) -> None:
        super().__init__()
        self.in_keys = [gaze_key, age_key]
        self.out_keys = [PILOT_CENTER_KEY, PILOT_VALID_KEY, PILOT_AGE_KEY]

    def _age(self, tensordict: TensorDictBase) -> torch.Tensor:
        shape = tensordict.batch_size
        age = tensordict.get(self.in_keys[1], None)
        if age is None:
            return torch.zeros(shape)
        if not age.is_floating_point():
            raise TypeError(f"{self.in_keys[1]} must be floating seconds. Got {age.dtype}.")
        if age.numel() != shape.numel():
            raise ValueError(f"{self.in_keys[1]} must have shape {tuple(shape)} (one age a sample). "
                             f"Got shape {tuple(age.shape)}.")
        return age.reshape(shape).float().clamp_min(0.0)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        gaze = tensordict.get(self.in_keys[0], None)
        shape = tensordict.batch_size
        tensordict.set(PILOT_AGE_KEY, self._age(tensordict))
        if gaze is None:
            center = torch.full((*shape, 2), float("nan"))
            valid = torch.zeros(shape, dtype=torch.bool)
        else:
            if gaze.shape[-1] != 3:
                raise ValueError(f"{self.in_keys[0]} must have shape (..., 3) = (x, y, valid). "
                                 f"Got shape {tuple(gaze.shape)}.")
            xy = gaze[..., :2].float()
            valid = (gaze[..., 2] > 0.5) & finite_rows(xy, xy.ndim - 1) & (xy >= 0).all(-1) & (xy <= 1).all(-1)
            center = torch.where(valid.unsqueeze(-1), xy, torch.full_like(xy, float("nan")))
        tensordict.set(PILOT_CENTER_KEY, center)
        tensordict.set(PILOT_VALID_KEY, valid)
        return tensordict


class SaliencyAttention(TensorDictModuleBase):
    """The pilot-imitation network's saliency center as the pilot's attention.

    ``f_R`` carries its recurrent state under ``"pilot_recurrent_state"``, beside the
    guardian's ``"recurrent_state"``: the constructor sets ``f_R.recurrent_state_key`` to it,
    so ``f_R.make_tensordict_primer()`` (found by
    ``torchrl.modules.utils.get_primers_from_module``) primes that key.

    Args:
        f_R: a :class:`GuardianPolicy` trained on one pilot's flights.
        observation_key: the image key it reads (default: its config's).
    """

    def __init__(self, f_R: GuardianPolicy, observation_key: str | None = None) -> None:
        super().__init__()
        if not isinstance(f_R, GuardianPolicy):
            raise TypeError(f"f_R must be a GuardianPolicy. Got {type(f_R).__name__}.")
        if not f_R.write_saliency:
            raise ValueError("f_R must compute its saliency (write_saliency=True): it is the pilot's attention.")
        f_R.recurrent_state_key = PILOT_STATE_KEY
        self.f_R = f_R
        self.observation_key = observation_key or f_R.config.observation_key
        self.in_keys = [self.observation_key, PILOT_STATE_KEY, IS_INIT_KEY]
        if f_R.config.state_indices:
            self.in_keys.append(f_R.config.state_key)
        self.out_keys = [PILOT_CENTER_KEY, PILOT_VALID_KEY, PILOT_SALIENCY_KEY, ("next", PILOT_STATE_KEY)]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # f_R reads its own observation key; the rest of the tensordict stays unseen by it
        sub = TensorDict({self.f_R.config.observation_key: tensordict.get(self.observation_key)},
                         tensordict.batch_size)
        keys = [PILOT_STATE_KEY, IS_INIT_KEY, *([self.f_R.config.state_key] if self.f_R.config.state_indices else [])]
        for key in keys:
            value = tensordict.get(key, None)
            if value is not None:
                sub.set(key, value)
        lost = restart_lost_state(sub, PILOT_STATE_KEY)
        with torch.no_grad():
            self.f_R(sub)
        center = sub.get(CENTER_KEY)
        valid = torch.isfinite(center).all(-1)
        if lost is not None:
            valid = valid & ~lost.reshape(valid.shape)
        tensordict.set(PILOT_CENTER_KEY, center)
        tensordict.set(PILOT_VALID_KEY, valid)
        tensordict.set(PILOT_SALIENCY_KEY, sub.get(SALIENCY_KEY))
        tensordict.set(("next", PILOT_STATE_KEY), sub.get(("next", PILOT_STATE_KEY)))
        return tensordict
