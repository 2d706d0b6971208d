"""The guardian policy as a LeRobot ``PreTrainedPolicy`` (what lerobot-train and lerobot-eval run).

A thin adapter: the network is the package's :class:`~guardian_policy.policies.GuardianPolicy`
(``self.model``), its loss the package trainer's (:mod:`guardian_policy.training.loop`); this
file maps LeRobot's batch keys onto them and keeps the recurrent state between
``select_action`` calls.
"""

from __future__ import annotations

from typing import Any

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor

from guardian_policy.lerobot.configuration_guardian_lerobot import GuardianLeRobotConfig
from guardian_policy.policies.modeling_guardian import GuardianPolicy
from guardian_policy.training.loop import BehaviourCloning, loss_weights
from guardian_policy.utils.checks import check_tensor

ACTION_IS_PAD = f"{ACTION}_is_pad"


class GuardianLeRobotPolicy(PreTrainedPolicy):
    """Conv backbone -> dense -> CfC (or LSTM) -> action, behind LeRobot's policy interface.

    - ``forward(batch) -> (loss, info)``: the action head's masked loss (MSE for the tanh
      head, two-hot cross-entropy for the binned one) over windows ``(B, T, ...)``, padding
      and the ``burn_in`` frames left out, each window unrolled from the zero state.
    - ``select_action(batch) -> (B, A)``: one control step from ``(B, C, H, W)``; the
      recurrent state carries over to the next call until :meth:`reset`.

    Inputs and outputs are in LeRobot's normalized units (the processors of
    :mod:`.processor_guardian_lerobot` map them from and to the dataset's).

    Args:
        config: the LeRobot config; its ``input_features`` / ``output_features`` must be set
            (``make_policy`` does it from the dataset or the env).

    Keyword Args:
        dataset_stats, dataset_meta: passed by ``make_policy``; unused (the processors
            normalize).

    Examples:
        >>> from lerobot.configs.types import FeatureType, PolicyFeature
        >>> cfg = GuardianLeRobotConfig(device="cpu", hidden_size=8, input_features={
        ...     "observation.images.raycast": PolicyFeature(FeatureType.VISUAL, (3, 19, 33))},
        ...     output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))})
        >>> policy = GuardianLeRobotPolicy(cfg)
        >>> policy.select_action({"observation.images.raycast": torch.rand(4, 3, 19, 33)}).shape
        torch.Size([4, 2])
    """

    config_class = GuardianLeRobotConfig
    name = "guardian"

    def __init__(self, config: GuardianLeRobotConfig, **kwargs: Any) -> None:
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.image_key = config.image_feature_key
        self.model = GuardianPolicy(config.guardian_config(), write_saliency=False)
        guardian = self.model.config
        self.register_buffer("action_low", torch.tensor(guardian.action_low), persistent=False)
        self.register_buffer("action_high", torch.tensor(guardian.action_high), persistent=False)
        self._state: Tensor | None = None
        self.reset()

    def get_optim_params(self) -> list[dict[str, Any]]:
        return [{"params": [p for p in self.parameters() if p.requires_grad]}]

    def reset(self) -> None:
        """Forget the recurrent state: call whenever the env is reset."""
        self._state = None

    def _proprio(self, batch: dict[str, Tensor], lead: int) -> Tensor | None:
        """``observation.state`` as (B, T, S) when the network reads it, else None."""
        if not self.config.state_indices:
            return None
        if OBS_STATE not in batch:
            raise KeyError(f"batch must hold {OBS_STATE}: state_indices={self.config.state_indices} "
                           f"reads it. Got keys {sorted(batch)}.")
        state = batch[OBS_STATE]
        return state if lead == 2 else state.unsqueeze(1)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Any]]:
        """Training loss over a batch of windows.

        Args:
            batch: ``image_key`` (B, T, C, H, W), ``action`` (B, T, A), optional
                ``action_is_pad`` (B, T) bool and ``observation.state`` (B, T, S).

        Returns:
            ``(loss, info)``: the scalar loss and ``info`` with its float value under the
            head's loss name (``"mse"`` or ``"cross_entropy"``) and the frames that counted.
        """
        obs = check_tensor(self.image_key, batch[self.image_key], ndim=5)  # (B, T, C, H, W)
        actions = check_tensor(ACTION, batch[ACTION], ndim=3)  # (B, T, A)
        pad = batch.get(ACTION_IS_PAD)
        mask = torch.ones(actions.shape[:2], dtype=torch.bool, device=actions.device) if pad is None else ~pad
        is_init = torch.zeros_like(mask)  # a window never crosses an episode start
        head_output, _ = BehaviourCloning(self.model)(obs, is_init, self._proprio(batch, 2))
        weights = loss_weights({"mask": mask, "action": actions}, self.config.burn_in,
                               self.config.label_magnitude_weight, self.action_low, self.action_high)
        loss = self.model.action_loss(head_output, actions, weights)
        counted = float((weights > 0).sum())
        return loss, {self.model.loss_name: float(loss.detach()), "frames": counted}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """One control step as a chunk of one, ``(B, 1, A)``; steps the state as
        :meth:`select_action` does."""
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """The action for the current frame, the recurrent state stepped.

        Args:
            batch: ``image_key`` (B, C, H, W) in [0, 1] and, with ``state_indices``,
                ``observation.state`` (B, S).

        Returns:
            (B, A) normalized action.

        Raises:
            ValueError: an image of another shape, or a batch of another size than the one
                the state was started with (call :meth:`reset` between episodes).
        """
        self.eval()
        obs = check_tensor(self.image_key, batch[self.image_key], ndim=4,
                           shape=self.model.config.image_shape)  # (B, C, H, W)
        if self._state is not None and self._state.shape[0] != obs.shape[0]:
            raise ValueError(
                f"{self.image_key} must keep the batch size of the running episode "
                f"({self._state.shape[0]}); call reset() to start new ones. Got {obs.shape[0]}."
            )
        action, states, _ = self.model.run(obs.unsqueeze(1), self._state, proprio=self._proprio(batch, 1))
        self._state = states[:, -1]  # (B, S)
        return action[:, -1]
