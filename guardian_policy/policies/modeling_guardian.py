"""The guardian policy ``f_G``: image -> action, VisualBackProp saliency and attention center.

The same architecture serves as the pilot-imitation network ``f_R``, whose saliency stands
in for a pilot's attention when no eye tracker is used.
"""

from __future__ import annotations

import json
import re
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from guardian_policy.attention.centers import weighted_center
from guardian_policy.attention.visual_backprop import vbp_unchecked
from guardian_policy.keys import (
    ACTION_KEY,
    CENTER_KEY,
    IS_INIT_KEY,
    RECURRENT_STATE_KEY,
    SALIENCY_KEY,
)
from guardian_policy.policies import hub
from guardian_policy.policies.action_heads import build_action_head
from guardian_policy.policies.backbone import ConvBackbone
from guardian_policy.policies.configuration_guardian import GuardianConfig
from guardian_policy.policies.hub import (
    MODEL_CARD_NAME,
    PRETRAINED_DIR,
    check_hub_id,
    hub_snapshot,
    is_hub_id,
)
from guardian_policy.policies.recurrent import (
    CfCCore,
    LSTMCore,
    NestedKey,
    RecurrentCore,
    read_sequence,
    resolve_recurrent_mode,
    state_primer,
    write_sequence,
)
from guardian_policy.utils.checks import all_finite, check_tensor, value_range
from guardian_policy.utils.files import file_sha256, read_json

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
PICKLE_SUFFIXES = (".pt", ".pth", ".bin", ".ckpt", ".pkl", ".pickle")
CHECKSUM_FIELD = "weights_sha256"
"""Field of ``config.json``: the hex SHA-256 of ``model.safetensors``, checked on load."""
SHIPPED_NAME = re.compile(r"[A-Za-z0-9_\-]+")
"""What a shipped policy's name may be (no path separators, no ``..``)."""
HUB_FILES = (CONFIG_NAME, WEIGHTS_NAME, MODEL_CARD_NAME)
"""What a Hub repo of a guardian holds, and all that is fetched from one."""


def _is_key(key: object) -> bool:
    """A TensorDict key: a non-empty string or a non-empty tuple of them."""
    return (isinstance(key, str) and bool(key)) or (
        isinstance(key, tuple) and bool(key) and all(isinstance(k, str) and k for k in key))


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

    ``"recurrent_state"`` is the default of ``recurrent_state_key``: a second network in the
    same tensordict (the pilot model ``f_R`` beside the guardian) carries its state under a
    key of its own, and its :meth:`make_tensordict_primer` names that key, so
    ``torchrl.modules.utils.get_primers_from_module`` finds one primer per key.

    ``T`` is present in recurrent mode (``torchrl.modules.set_recurrent_mode(True)``), as
    for :class:`torchrl.modules.LSTMModule`.

    Args:
        config: the architecture.

    Keyword Args:
        write_saliency: compute the saliency and center (turn off for training speed).
        default_recurrent_mode: mode outside a ``set_recurrent_mode`` context.
        recurrent_state_key: where the recurrent state is read and written
            (``("next", key)``); see :attr:`recurrent_state_key`.
        head_output_key: also write the action head's raw output there (``(*B[, T], A)``
            pre-tanh values for ``action_head="tanh"``): the location of the
            :mod:`~guardian_policy.training.finetune` actor's ``TanhNormal``, whose
            deterministic sample is then this policy's action. None: not written.
        action_key: where the action is written; None: not written (the fine-tuner's actor
            writes its sampled action under ``"action"`` and must not have it overwritten).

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
        recurrent_state_key: NestedKey = RECURRENT_STATE_KEY,
        head_output_key: NestedKey | None = None,
        action_key: NestedKey | None = ACTION_KEY,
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
        for name, key in (("head_output_key", head_output_key), ("action_key", action_key)):
            if key is not None and not _is_key(key):
                raise ValueError(f"{name} must be None or a non-empty string or tuple of strings. Got {key!r}.")
        if head_output_key is not None and head_output_key in (action_key, config.observation_key):
            raise ValueError(f"head_output_key must differ from action_key and the observation key. "
                             f"Got {head_output_key!r}.")
        self.head_output_key, self.action_key = head_output_key, action_key
        self.recurrent_state_key = recurrent_state_key

    # --- TorchRL plumbing ---

    @property
    def recurrent_state_key(self) -> NestedKey:
        """The key of the recurrent state (in) and of ``("next", key)`` (out); setting it
        rewrites :attr:`in_keys` and :attr:`out_keys`."""
        return self._state_key

    @recurrent_state_key.setter
    def recurrent_state_key(self, key: NestedKey) -> None:
        if not _is_key(key):
            raise ValueError(f"recurrent_state_key must be a non-empty string or tuple of strings. Got {key!r}.")
        if key in (self.config.observation_key, self.config.state_key, IS_INIT_KEY, ACTION_KEY):
            raise ValueError(f"recurrent_state_key must differ from the keys the policy reads and writes. Got {key!r}.")
        self._state_key = key
        self.in_keys = [self.config.observation_key, key, IS_INIT_KEY]
        if self.config.state_indices:
            self.in_keys.insert(1, self.config.state_key)
        written = (self.action_key, SALIENCY_KEY, CENTER_KEY, ("next", key), self.head_output_key)
        self.out_keys = [k for k in written if k is not None]

    @property
    def recurrent_mode(self) -> bool:
        return resolve_recurrent_mode(self._recurrent_mode)

    @property
    def state_size(self) -> int:
        return self.core.state_size

    def make_tensordict_primer(self):
        """The env-side spec of the zero recurrent state under :attr:`recurrent_state_key`
        (a ``TensorDictPrimer``)."""
        return state_primer(self.core.state_size, self.recurrent_state_key)

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        """Zero state (batch, S) on the policy's device."""
        return self.action_head.weight.new_zeros(batch, self.core.state_size)

    # --- computation ---

    def _check_observation(self, obs: torch.Tensor) -> None:
        lo, hi = value_range(obs)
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
        if not all_finite(vec):
            raise ValueError(f"{key} must be finite.")
        return vec

    def _check_recurrent_state(self, tensordict: TensorDictBase) -> None:
        key = self.recurrent_state_key
        state = tensordict.get(key, None)
        if state is None:
            return
        batch = tuple(tensordict.batch_size)
        if not isinstance(state, torch.Tensor) or tuple(state.shape) != (*batch, self.state_size):
            got = tuple(state.shape) if isinstance(state, torch.Tensor) else type(state).__name__
            raise ValueError(
                f"{key} must have shape (*batch, S) = {(*batch, self.state_size)}: this policy's "
                f"{self.config.head} keeps S={self.state_size} numbers per flight "
                f"(make_tensordict_primer() builds it). Got {got}."
            )
        check_tensor(str(key), state)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Read the keys of the class table, write the action, saliency, center and next state.

        Float64 inputs (observation, state vector, recurrent state, ``dt``) are computed in the
        weights' dtype (float32 for the shipped policies); the outputs have that dtype.
        """
        self._check_recurrent_state(tensordict)
        obs, state, is_init, dt, batch_shape = read_sequence(
            tensordict,
            self.config.observation_key,
            recurrent=self.recurrent_mode,
            feature_shape=self.config.image_shape,
            default_dt=self.config.dt,
            state_key=self.recurrent_state_key,
        )
        self._check_observation(obs)
        dtype = self.action_head.weight.dtype
        obs, dt = obs.to(dtype), dt.to(dtype)
        state = None if state is None else state.to(dtype)
        proprio = self._read_state_vector(tensordict, obs.shape[:2])
        action, states, saliency, head_output = self.run(obs, state, is_init, dt, proprio,
                                                         return_head_output=True)
        if self.action_key is not None:
            tensordict.set(self.action_key, write_sequence(action, batch_shape))
        if self.head_output_key is not None:
            tensordict.set(self.head_output_key, write_sequence(head_output, batch_shape))
        tensordict.set(("next", self.recurrent_state_key), write_sequence(states, batch_shape))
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
        """Write ``model.safetensors`` and ``config.json`` (with the weights' SHA-256 under
        ``weights_sha256``, which :meth:`from_pretrained` checks) into ``directory`` (created)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        save_file(tensors, str(directory / WEIGHTS_NAME), metadata={"format": "pt"})
        # the checksum goes last: the other fields keep the bytes they had before it existed
        payload = {"type": "guardian", **self.config.to_dict(),
                   CHECKSUM_FIELD: file_sha256(directory / WEIGHTS_NAME)}
        (directory / CONFIG_NAME).write_text(json.dumps(payload, indent=2) + "\n")
        return directory

    @classmethod
    def from_pretrained(
        cls,
        name_or_path: str | Path,
        *,
        revision: str | None = None,
        cache_dir: str | Path | None = None,
        map_location: str | torch.device = "cpu",
        verify_weights: bool = True,
        **kwargs,
    ) -> GuardianPolicy:
        """Load a policy saved by :meth:`save_pretrained`: a shipped name, a folder or a Hub id.

        ``name_or_path`` is, in this order: an existing folder (a saved policy, or a training
        run whose best checkpoint is taken, its last one where it evaluated none); a shipped
        name (:func:`available_pretrained`, a bare name matching ``SHIPPED_NAME``); a Hugging
        Face Hub id ``"org/name"`` (exactly one ``/``, never ``..``), read from the local Hub cache, by ``huggingface_hub``'s
        ``snapshot_download`` (see :mod:`~guardian_policy.policies.hub`). While
        ``HF_HUB_OFFLINE`` is set nothing is downloaded: the snapshot must be in the cache.

        Every config field is type-checked and every weight must be finite; errors name the
        file and the field or tensor. Where ``config.json`` holds ``weights_sha256`` the
        weights file must have that SHA-256 (Hub snapshots included). To load weights edited
        on purpose, pass ``verify_weights=False`` or delete the field (folders saved before
        the field existed have none and load unchecked).

        Pickle checkpoints (``.pt``, ``.pth``, ``.bin``, ...) are refused: unpickling runs
        arbitrary code from the file.

        Args:
            name_or_path: shipped name, folder, or Hub id ``"org/name"``.

        Keyword Args:
            revision: Hub ids only: a branch, tag or commit hash (None: ``"main"``).
            cache_dir: Hub ids only: the Hub cache (None: ``HF_HUB_CACHE``, or
                ``HF_HOME/hub``, as huggingface_hub resolves it).
            map_location: device of the weights.
            verify_weights: check ``weights_sha256``.
            **kwargs: passed to the constructor (``write_saliency``, ``default_recurrent_mode``,
                ``recurrent_state_key``).

        Raises:
            FileNotFoundError: no such shipped name or folder, or the Hub id at that revision
                is not in the cache; the message names the id, the revision and the cache.
            ValueError: a pickle path, ``revision`` given for a folder or shipped name, a
                damaged config or weights file.
        """
        directory = resolve_pretrained(name_or_path, revision=revision, cache_dir=cache_dir)
        config, checksum = read_config(directory)
        policy = cls(config, **kwargs)
        state = read_weights(directory, map_location, expected_sha256=checksum if verify_weights else None)
        load_weights_into(policy, state, directory / WEIGHTS_NAME)
        # push_to_hub uploads this folder's own model card while the weights are still its
        policy.pretrained_folder = directory
        return policy.to(map_location)

    def push_to_hub(
        self,
        repo_id: str,
        *,
        revision: str | None = None,
        private: bool | None = None,
        token: str | None = None,
        commit_message: str = "Upload guardian policy",
        model_card: str | None = None,
        api: Any = None,
    ) -> Any:
        """Upload this policy to the Hugging Face Hub as ``config.json`` + ``model.safetensors``
        + ``README.md`` (the model card), in one commit, so that
        ``GuardianPolicy.from_pretrained(repo_id)`` loads it back.

        The files are those :meth:`save_pretrained` writes (the config with the weights'
        SHA-256), nothing else: no training state, no pickle. The repo is created if
        missing. This needs the network and a Hub token with write access.

        Args:
            repo_id: ``"org/name"``.

        Keyword Args:
            revision: the branch to commit to (created if missing; None: ``"main"``).
            private: visibility of a repo created here (None: the account's default).
            token: Hub token (None: the one ``hf auth login`` stored).
            commit_message: message of the commit.
            model_card: the ``README.md`` text (None: :func:`~guardian_policy.policies.hub.upload_card`:
                the card of the folder this policy was loaded from while its weights are
                unchanged, e.g. a shipped policy's, else the architecture and how to load it).
            api: an ``huggingface_hub.HfApi`` to use (None: ``HfApi(token=token)``).

        Returns:
            the commit (``huggingface_hub.CommitInfo``; ``.commit_url``, ``.oid``).

        Raises:
            ValueError: ``repo_id`` or ``revision`` is malformed.
            RuntimeError: ``HF_HUB_OFFLINE`` is set (and no ``api`` was given).
        """
        check_hub_id(repo_id)
        if model_card is not None and not isinstance(model_card, str):
            raise TypeError(f"model_card must be the README.md text (str) or None. Got "
                            f"{type(model_card).__name__}.")
        with tempfile.TemporaryDirectory(prefix="guardian_push_") as tmp:
            folder = self.save_pretrained(tmp)
            card = (hub.upload_card(repo_id, self.config, folder, getattr(self, "pretrained_folder", None))
                    if model_card is None else model_card)
            (folder / MODEL_CARD_NAME).write_text(card)
            return hub.push_files(folder, repo_id, (CONFIG_NAME, WEIGHTS_NAME, MODEL_CARD_NAME),
                              revision=revision, private=private, token=token,
                              commit_message=commit_message, api=api)


def read_config(directory: str | Path) -> tuple[GuardianConfig, str | None]:
    """The :class:`GuardianConfig` in ``directory/config.json`` and its ``weights_sha256``
    (None when absent).

    Raises:
        ValueError, TypeError: not JSON, not a guardian config, an unknown field, a field of
            the wrong type or value; the message names the file.
    """
    path = Path(directory) / CONFIG_NAME
    data = read_json(path)
    kind = data.pop("type", "guardian")
    if kind != "guardian":
        raise ValueError(f"{path} describes a {kind!r} policy, not 'guardian'.")
    checksum = data.pop(CHECKSUM_FIELD, None)
    if checksum is not None and not (isinstance(checksum, str) and re.fullmatch(r"[0-9a-f]{64}", checksum)):
        raise ValueError(f"{path}: {CHECKSUM_FIELD} must be 64 lowercase hex digits. Got {checksum!r}.")
    try:
        return GuardianConfig.from_dict(data), checksum
    except (TypeError, ValueError) as err:
        raise type(err)(f"{path}: {err}") from err


def read_weights(
    directory: str | Path, map_location: str | torch.device = "cpu", *, expected_sha256: str | None = None
) -> dict[str, torch.Tensor]:
    """The tensors of ``directory/model.safetensors``, each checked finite.

    Args:
        directory: a saved-policy folder.
        map_location: device to load onto.
        expected_sha256: the file's SHA-256 as ``config.json`` records it (None: unchecked).

    Raises:
        ValueError: a checksum mismatch, a truncated or corrupt file, a NaN or inf weight;
            naming the file (and the tensor).
    """
    path = Path(directory) / WEIGHTS_NAME
    if expected_sha256 is not None:
        actual = file_sha256(path)
        if actual != expected_sha256:
            raise ValueError(
                f"{path} does not match the {CHECKSUM_FIELD} of {path.parent / CONFIG_NAME}: expected "
                f"{expected_sha256}, got {actual}. The file is damaged or was changed after saving; for "
                f"weights you edited on purpose pass verify_weights=False or delete {CHECKSUM_FIELD}."
            )
    try:
        state = load_file(str(path), device=str(map_location))
    except (SafetensorError, OSError) as err:
        raise ValueError(f"{path} is not a readable safetensors file (truncated or corrupt?): {err}") from err
    for key, tensor in state.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            raise ValueError(f"{path}: tensor {key!r} must be finite. Got {bad} NaN or inf entries of "
                             f"{tensor.numel()}.")
    return state


def load_weights_into(module: torch.nn.Module, state: dict[str, Any], source: str | Path) -> None:
    """``module.load_state_dict(state)`` with a missing, unexpected or misshapen tensor reported
    as a ValueError naming ``source`` (the file the tensors came from)."""
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        raise ValueError(f"{source} does not fit the architecture of its config: {err}") from err


def available_pretrained() -> list[str]:
    """Names of the policies shipped inside the package."""
    if not PRETRAINED_DIR.is_dir():
        return []
    return sorted(p.name for p in PRETRAINED_DIR.iterdir() if (p / CONFIG_NAME).is_file())


def resolve_pretrained(name_or_path: str | Path, *, revision: str | None = None,
                       cache_dir: str | Path | None = None) -> Path:
    """Folder of a saved policy from a saved-policy folder, a training run folder (its best
    checkpoint), a shipped name or a Hub id ``"org/name"`` (its snapshot in the local Hub
    cache, at ``revision``); refuses pickle files.

    See :meth:`GuardianPolicy.from_pretrained` for the order and the errors.
    """
    path = Path(name_or_path)
    if path.suffix in PICKLE_SUFFIXES:
        raise ValueError(
            f"name_or_path points at a pickle checkpoint ({path}). Pickle files are refused "
            "because loading them runs arbitrary code; save policies with save_pretrained() "
            f"as {CONFIG_NAME} + {WEIGHTS_NAME}."
        )
    # only a bare name is looked up among the shipped ones: "../x" must not leave the folder
    shipped = SHIPPED_NAME.fullmatch(str(name_or_path)) is not None
    if not path.is_dir() and shipped and (PRETRAINED_DIR / str(name_or_path)).is_dir():
        path = PRETRAINED_DIR / str(name_or_path)
    if path.is_dir():
        if revision is not None:
            raise ValueError(f"revision applies to Hub ids only; name_or_path {str(name_or_path)!r} is "
                             f"the folder {path}. Got revision={revision!r}.")
    elif isinstance(name_or_path, str) and is_hub_id(name_or_path):
        path = hub_snapshot(name_or_path, HUB_FILES, revision=revision, cache_dir=cache_dir)
    elif revision is not None:
        raise ValueError(f"revision applies to Hub ids 'org/name' only. Got name_or_path="
                         f"{str(name_or_path)!r}, revision={revision!r}.")
    best, last = path / "checkpoints" / "best.json", path / "checkpoints" / "last.json"
    if path.is_dir() and not (path / WEIGHTS_NAME).is_file() and (best.is_file() or last.is_file()):
        # a training run folder: its best checkpoint (chosen by the closed-loop metric), or
        # its last one where the run evaluated none
        pointer = best if best.is_file() else last
        path = pointer.parent / checkpoint_name(read_json(pointer).get("path"), pointer)
    if not path.is_dir():
        raise FileNotFoundError(
            f"name_or_path must be a shipped policy name {available_pretrained()}, a folder "
            f"holding {CONFIG_NAME} and {WEIGHTS_NAME}, or a Hugging Face Hub id 'org/name' "
            f"(exactly one '/', no '..'). Got {str(name_or_path)!r}."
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


def checkpoint_name(value: object, pointer: Path) -> str:
    """The ``path`` entry of a run's ``best.json``/``last.json`` (``pointer``), checked to name
    a folder beside it: a bare ``step_XXXXXX`` name, not a path out of the run."""
    if not isinstance(value, str) or not SHIPPED_NAME.fullmatch(value):
        raise ValueError(f"{pointer}: path must be a checkpoint folder's name (such as 'step_000200'). "
                         f"Got {value!r}.")
    return value
