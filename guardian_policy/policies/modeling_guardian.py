"""The guardian policy ``f_G``: image -> action, VisualBackProp saliency and attention center.

The same architecture serves as the pilot-imitation network ``f_R``, whose saliency stands
in for a pilot's attention when no eye tracker is used.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from guardian_policy.attention.centers import weighted_center
from guardian_policy.attention.visual_backprop import vbp_unchecked
from guardian_policy.policies.action_heads import build_action_head
from guardian_policy.policies.backbone import ConvBackbone
from guardian_policy.policies.configuration_guardian import GuardianConfig
from guardian_policy.policies.recurrent import (
    IS_INIT_KEY,
    STATE_KEY,
    CfCCore,
    LSTMCore,
    RecurrentCore,
    read_sequence,
    resolve_recurrent_mode,
    state_primer,
    write_sequence,
)

ACTION_KEY = "action"
SALIENCY_KEY = "saliency"
CENTER_KEY = "attention_center"
CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
PICKLE_SUFFIXES = (".pt", ".pth", ".bin", ".ckpt", ".pkl", ".pickle")
PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"


def build_core(config: GuardianConfig, input_size: int) -> RecurrentCore:
    """The recurrent head the config asks for."""
    if config.head == "cfc":
        return CfCCore(
            input_size,
            config.hidden_size,
            mode=config.cfc_mode,
            backbone_units=config.cfc_backbone_units,
            backbone_layers=config.cfc_backbone_layers,
            ncp_output_size=config.ncp_output_size,
        )
    return LSTMCore(input_size, config.hidden_size)


class GuardianPolicy(TensorDictModuleBase):
    """Conv backbone -> dense -> CfC (or LSTM) -> action head -> action bounded to the action space.

    The action head (``config.action_head``, see :mod:`.action_heads`) is a tanh regression or a
    binned classification decoded around its most probable bin.

    One forward pass writes the action, the VisualBackProp saliency of the conv stack and
    the saliency's weighted center, and the next recurrent state.

    Keys:

    ====================================  =========================  ==========================
    key                                   shape                      meaning
    ====================================  =========================  ==========================
    ``"observation"`` (in)                (*B[, T], C, H, W) float   image in [0, 1]
    ``"state"`` (in, if ``state_indices``)  (*B[, T], S_env) float  the env's state vector
    ``"recurrent_state"`` (in, optional)  (*B[, T], S)               state before the step
    ``"is_init"`` (in, optional)          (*B[, T], 1) bool          episode starts here
    ``"dt"`` (in, optional)               (*B[, T], 1)               seconds since last step
    ``"action"`` (out)                    (*B[, T], action_dim)      within action_low/high
    ``"saliency"`` (out)                  (*B[, T], H, W)            VBP map in [0, 1]
    ``"attention_center"`` (out)          (*B[, T], 2)               (x, y) normalized, NaN if
                                                                     the map is all zero
    ``("next", "recurrent_state")`` (out)  (*B[, T], S)
    ====================================  =========================  ==========================

    ``T`` is present in recurrent mode (``torchrl.modules.set_recurrent_mode(True)``), as
    for :class:`torchrl.modules.LSTMModule`.

    Args:
        config: the architecture.

    Keyword Args:
        write_saliency: compute the saliency and center (turn off for training speed).
        default_recurrent_mode: mode outside a ``set_recurrent_mode`` context.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> policy = GuardianPolicy(GuardianConfig())
        >>> td = TensorDict({"observation": torch.rand(4, 3, 19, 33)}, [4])
        >>> out = policy(td)
        >>> out["action"].shape, out["saliency"].shape, out["attention_center"].shape
        (torch.Size([4, 2]), torch.Size([4, 19, 33]), torch.Size([4, 2]))
    """

    def __init__(
        self,
        config: GuardianConfig,
        *,
        write_saliency: bool = True,
        default_recurrent_mode: bool | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(config, GuardianConfig):
            raise TypeError(f"config must be a GuardianConfig. Got {type(config).__name__}.")
        self.config = config
        self.backbone = ConvBackbone(config.image_shape, config.conv_layers, config.dense_units)
        self.core = build_core(config, self.backbone.output_size + len(config.state_indices))
        self.register_buffer("state_index", torch.tensor(config.state_indices, dtype=torch.long), persistent=False)
        self.action_head = build_action_head(
            config.action_head, self.core.output_size, config.action_low, config.action_high,
            bins=config.action_bins, window=config.bin_decode_window,
        )
        self.write_saliency = write_saliency
        self._recurrent_mode = default_recurrent_mode
        self.in_keys = [config.observation_key, STATE_KEY, IS_INIT_KEY]
        if config.state_indices:
            self.in_keys.insert(1, config.state_key)
        self.out_keys = [ACTION_KEY, SALIENCY_KEY, CENTER_KEY, ("next", STATE_KEY)]

    # --- TorchRL plumbing ---

    @property
    def recurrent_mode(self) -> bool:
        return resolve_recurrent_mode(self._recurrent_mode)

    @property
    def state_size(self) -> int:
        return self.core.state_size

    def make_tensordict_primer(self):
        """The env-side spec of the zero recurrent state (a ``TensorDictPrimer``)."""
        return state_primer(self.core.state_size)

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        """Zero state (batch, S) on the policy's device."""
        return self.action_head.weight.new_zeros(batch, self.core.state_size)

    # --- computation ---

    def _check_observation(self, obs: torch.Tensor) -> None:
        lo, hi = float(obs.min()), float(obs.max())
        if lo < -1e-6 or hi > 1 + 1e-6:
            raise ValueError(
                f"{self.config.observation_key} must lie in [0, 1] (float images). "
                f"Got values in [{lo:.4g}, {hi:.4g}]."
            )

    def _read_state_vector(self, tensordict: TensorDictBase, lead: torch.Size) -> torch.Tensor | None:
        """The env state vector as (N, T, S_env), checked, or None when the config reads none."""
        if not self.config.state_indices:
            return None
        key = self.config.state_key
        vec = tensordict.get(key, None)
        if vec is None:
            raise KeyError(f"this policy reads the env state vector under {key!r} "
                           f"(state_indices={self.config.state_indices}); the tensordict has none.")
        vec = vec.reshape(*lead, -1)
        if vec.shape[-1] <= max(self.config.state_indices):
            raise ValueError(f"{key} must have more than {max(self.config.state_indices)} entries "
                             f"(state_indices). Got {vec.shape[-1]}.")
        if not torch.isfinite(vec).all():
            raise ValueError(f"{key} must be finite.")
        return vec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs, state, is_init, dt, batch_shape = read_sequence(
            tensordict,
            self.config.observation_key,
            recurrent=self.recurrent_mode,
            feature_shape=self.config.image_shape,
            default_dt=self.config.dt,
        )
        self._check_observation(obs)
        proprio = self._read_state_vector(tensordict, obs.shape[:2])
        action, states, saliency = self.run(obs, state, is_init, dt, proprio)
        tensordict.set(ACTION_KEY, write_sequence(action, batch_shape))
        tensordict.set(("next", STATE_KEY), write_sequence(states, batch_shape))
        if saliency is not None:
            center = weighted_center(saliency.flatten(0, 1))[0].view(*saliency.shape[:2], 2)
            tensordict.set(SALIENCY_KEY, write_sequence(saliency, batch_shape))
            tensordict.set(CENTER_KEY, write_sequence(center, batch_shape))
        return tensordict

    def run(
        self,
        obs: torch.Tensor,
        state: torch.Tensor | None = None,
        is_init: torch.Tensor | None = None,
        dt: torch.Tensor | None = None,
        proprio: torch.Tensor | None = None,
        *,
        return_head_output: bool = False,
    ) -> tuple[torch.Tensor, ...]:
        """Tensor-level forward without key handling or input checks.

        Args:
            obs: (N, T, C, H, W) images.
            state: (N, S) state before the first step, or None for zeros.
            is_init: (N, T) bool resets, or None.
            dt: (N, T, 1) elapsed seconds, or None for ``1 / fps``.
            proprio: (N, T, S_env) env state vectors; required when the config has
                ``state_indices`` (the entries it reads), ignored otherwise.
            return_head_output: also return the action head's raw output, what
                :meth:`action_loss` takes: (N, T, A) pre-tanh values for ``action_head="tanh"``,
                (N, T, A, K) logits for ``"binned"``.

        Returns:
            ``(action (N, T, A), states (N, T, S), saliency (N, T, H, W) or None)``, and
            ``head_output`` fourth when ``return_head_output``.
        """
        n, t = obs.shape[:2]
        if dt is None:
            dt = obs.new_full((n, t, 1), self.config.dt)
        features, activations = self.backbone(obs.flatten(0, 1))
        features = features.view(n, t, -1)
        if self.config.state_indices:
            if proprio is None:
                raise ValueError(f"proprio must be given: this policy reads state entries {self.config.state_indices}.")
            features = torch.cat([features, proprio.index_select(-1, self.state_index).to(features.dtype)], -1)
        y, states = self.core.unroll(features, state, is_init, dt)
        head_output = self.action_head(y)
        action = self.action_head.decode(head_output)
        saliency = None
        if self.write_saliency:
            with torch.no_grad():
                saliency = vbp_unchecked(
                    activations,
                    list(self.backbone.convs),
                    self.config.image_shape[1:],
                    normalize_layers=self.config.vbp_normalize_layers,
                ).view(n, t, *self.config.image_shape[1:])
        if return_head_output:
            return action, states, saliency, head_output
        return action, states, saliency

    def action_loss(self, head_output: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The behaviour-cloning loss of the action head (MSE for tanh, two-hot cross-entropy
        for binned; :attr:`loss_name` says which).

        Args:
            head_output: ``run(..., return_head_output=True)[3]``, (B, T, A) or (B, T, A, K).
            target: (B, T, A) expert actions.
            mask: (B, T) bool, the frames that count, or float frame weights (weighted mean).

        Returns:
            scalar loss, averaged over the masked frames.
        """
        return self.action_head.loss(head_output, target, mask)

    @property
    def loss_name(self) -> str:
        """What :meth:`action_loss` computes: ``"mse"`` or ``"cross_entropy"``."""
        return self.action_head.loss_name

    # --- persistence ---

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write ``config.json`` and ``model.safetensors`` into ``directory`` (created)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        payload = {"type": "guardian", **self.config.to_dict()}
        (directory / CONFIG_NAME).write_text(json.dumps(payload, indent=2) + "\n")
        tensors = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        save_file(tensors, str(directory / WEIGHTS_NAME), metadata={"format": "pt"})
        return directory

    @classmethod
    def from_pretrained(
        cls, name_or_path: str | Path, *, map_location: str | torch.device = "cpu", **kwargs
    ) -> GuardianPolicy:
        """Load a policy saved by :meth:`save_pretrained`: a shipped name or a folder.

        Pickle checkpoints (``.pt``, ``.pth``, ``.bin``, ...) are refused: unpickling runs
        arbitrary code from the file.
        """
        directory = resolve_pretrained(name_or_path)
        data = json.loads((directory / CONFIG_NAME).read_text())
        kind = data.pop("type", "guardian")
        if kind != "guardian":
            raise ValueError(f"{directory / CONFIG_NAME} describes a {kind!r} policy, not 'guardian'.")
        policy = cls(GuardianConfig.from_dict(data), **kwargs)
        state = load_file(str(directory / WEIGHTS_NAME), device=str(map_location))
        policy.load_state_dict(state)
        return policy.to(map_location)


def available_pretrained() -> list[str]:
    """Names of the policies shipped inside the package."""
    if not PRETRAINED_DIR.is_dir():
        return []
    return sorted(p.name for p in PRETRAINED_DIR.iterdir() if (p / CONFIG_NAME).is_file())


def resolve_pretrained(name_or_path: str | Path) -> Path:
    """Folder of a saved policy from a shipped name, a saved-policy folder or a training run
    folder (its best checkpoint); refuses pickle files."""
    path = Path(name_or_path)
    if path.suffix in PICKLE_SUFFIXES:
        raise ValueError(
            f"name_or_path points at a pickle checkpoint ({path}). Pickle files are refused "
            "because loading them runs arbitrary code; save policies with save_pretrained() "
            f"as {CONFIG_NAME} + {WEIGHTS_NAME}."
        )
    if not path.is_dir() and (PRETRAINED_DIR / str(name_or_path)).is_dir():
        path = PRETRAINED_DIR / str(name_or_path)
    best = path / "checkpoints" / "best.json"
    if path.is_dir() and not (path / WEIGHTS_NAME).is_file() and best.is_file():
        # a training run folder: its best checkpoint (chosen by the closed-loop metric)
        path = path / "checkpoints" / json.loads(best.read_text())["path"]
    if not path.is_dir():
        raise FileNotFoundError(
            f"name_or_path must be a shipped policy name {available_pretrained()} or a folder "
            f"holding {CONFIG_NAME} and {WEIGHTS_NAME}. Got {str(name_or_path)!r}."
        )
    if not (path / WEIGHTS_NAME).is_file():
        pickles: Sequence[Path] = [p for p in path.iterdir() if p.suffix in PICKLE_SUFFIXES]
        why = (
            f" It holds pickle checkpoints {[p.name for p in pickles]}, which are refused because "
            "loading them runs arbitrary code."
            if pickles
            else ""
        )
        raise FileNotFoundError(f"{path} has no {WEIGHTS_NAME}.{why}")
    if not (path / CONFIG_NAME).is_file():
        raise FileNotFoundError(f"{path} has no {CONFIG_NAME}.")
    return path
