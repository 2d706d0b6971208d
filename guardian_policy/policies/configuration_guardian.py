"""Configuration of the guardian network ``f_G`` (and of the pilot-imitation ``f_R``)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

from guardian_policy.keys import ENV_STATE_KEY, OBSERVATION_KEY
from guardian_policy.policies.action_heads import ACTION_HEADS
from guardian_policy.policies.backbone import PRESETS
from guardian_policy.policies.recurrent import CFC_MODES

HEADS = ("cfc", "lstm")

FIELD_KINDS: dict[str, str] = {
    "image_shape": "int list", "observation_key": "str", "fps": "float", "state_indices": "int list",
    "state_key": "str", "preset": "str or None", "conv_layers": "int lists", "dense_units": "int",
    "head": "str", "hidden_size": "int", "cfc_mode": "str", "cfc_backbone_units": "int",
    "cfc_backbone_layers": "int", "ncp_output_size": "int or None", "action_dim": "int",
    "action_low": "float list", "action_high": "float list", "action_head": "str", "action_bins": "int",
    "bin_decode_window": "int", "vbp_normalize_layers": "bool",
}
"""What each field of :class:`GuardianConfig` must hold (a config.json read from disk is
checked against it before any value is used); floats must be finite."""


def _is_int(v: object) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_float(v: object) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


_KIND_TESTS = {
    "int": (_is_int, "an int"),
    "float": (_is_float, "a number"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "bool": (lambda v: isinstance(v, bool), "a bool (true/false)"),
}


def _check_kind(name: str, value: object, kind: str) -> None:
    """TypeError naming the field and the value when ``value`` is not a ``kind``
    (:data:`FIELD_KINDS`); ValueError naming them for a non-finite float."""
    base, _, suffix = kind.partition(" ")
    if suffix == "or None" and value is None:
        return
    test, what = _KIND_TESTS[base]
    listed = isinstance(value, (list, tuple))
    if suffix == "list":
        ok, what = listed and all(test(v) for v in value), f"a list of {base}s"
    elif suffix == "lists":
        ok = listed and all(isinstance(row, (list, tuple)) and all(test(v) for v in row) for row in value)
        what = f"a list of lists of {base}s"
    else:
        ok = test(value)
    if not ok:
        raise TypeError(f"{name} must be {what}. Got {value!r} ({type(value).__name__}).")
    if base == "float" and not all(math.isfinite(v) for v in (value if listed else [value])):
        raise ValueError(f"{name} must be finite. Got {value!r}.")


@dataclass
class GuardianConfig:
    """Architecture of a guardian policy: conv backbone -> dense -> CfC/LSTM -> action head.

    ``preset`` fills ``conv_layers`` and ``dense_units`` when they are left empty.
    """

    # --- inputs ---
    image_shape: tuple[int, int, int] = (3, 19, 33)
    """Observation shape (C, H, W), float in [0, 1]."""
    observation_key: str = OBSERVATION_KEY
    """TensorDict key of the image."""
    fps: float = 20.0
    """Control rate; ``dt = 1 / fps`` is the elapsed time fed to the CfC when the input has no ``dt``."""
    state_indices: list[int] = field(default_factory=list)
    """Entries of the env's state vector (TensorDict key ``state_key``) fed to the recurrent head
    beside the image features. Empty: the image alone, as in the paper. The canyon recipes give
    the aircraft's own instruments (air data and attitude), never its place in the canyon."""
    state_key: str = ENV_STATE_KEY
    """TensorDict key of the env's state vector, read only when ``state_indices`` is set."""

    # --- backbone ---
    preset: str | None = "canyon"
    """``"canyon"`` (3 conv layers, raycast images), ``"drone"`` (5 layers, 3x144x256 RGB) or None."""
    conv_layers: list[tuple[int, ...]] = field(default_factory=list)
    """``(filters, kernel, stride[, padding])`` per conv layer; empty takes the preset's."""
    dense_units: int = 0
    """Width of the dense layer after the convs; 0 takes the preset's."""

    # --- recurrent head ---
    head: str = "cfc"
    """``"cfc"`` (the guardian) or ``"lstm"`` (the paper's baseline)."""
    hidden_size: int = 32
    """CfC units / LSTM hidden size (with NCP wiring: number of neurons)."""
    cfc_mode: str = "default"
    """CfC variant: ``default``, ``no_gate`` or ``pure``."""
    cfc_backbone_units: int = 64
    cfc_backbone_layers: int = 1
    ncp_output_size: int | None = None
    """If set, wire the CfC with ``ncps.wirings.AutoNCP`` and this many motor neurons."""

    # --- action ---
    action_dim: int = 2
    action_low: list[float] = field(default_factory=lambda: [-1.0, -1.0])
    action_high: list[float] = field(default_factory=lambda: [1.0, 1.0])
    action_head: str = "tanh"
    """``"tanh"``: one value per dimension squashed into the bounds, trained by MSE (unimodal:
    an expert's left-or-right choices average out). ``"binned"``: ``action_bins`` logits per
    dimension, trained by cross-entropy, decoded around the most probable bin (multimodal)."""
    action_bins: int = 21
    """Binned head: bins per action dimension, centers evenly spaced from action_low to
    action_high inclusive."""
    bin_decode_window: int = 2
    """Binned head: the action is the probability-weighted mean of the centers within this many
    bins of the most probable one (0: that bin's center)."""

    # --- saliency ---
    vbp_normalize_layers: bool = False
    """Per-layer min-max normalization in VisualBackProp (off: the original algorithm)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_kind(f.name, getattr(self, f.name), FIELD_KINDS[f.name])
        self.image_shape = tuple(int(s) for s in self.image_shape)
        if len(self.image_shape) != 3 or min(self.image_shape) < 1:
            raise ValueError(f"image_shape must be (C, H, W) with positive sizes. Got {self.image_shape}.")
        if self.preset is not None and self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {tuple(PRESETS)} or None. Got {self.preset!r}.")
        if not self.conv_layers:
            if self.preset is None:
                raise ValueError("conv_layers must be given when preset is None.")
            self.conv_layers = list(PRESETS[self.preset]["conv_layers"])
        self.conv_layers = [tuple(int(v) for v in layer) for layer in self.conv_layers]
        if self.dense_units <= 0:
            if self.preset is None:
                raise ValueError(f"dense_units must be positive when preset is None. Got {self.dense_units}.")
            self.dense_units = int(PRESETS[self.preset]["dense_units"])
        if self.head not in HEADS:
            raise ValueError(f"head must be one of {HEADS}. Got {self.head!r}.")
        if self.cfc_mode not in CFC_MODES:
            raise ValueError(f"cfc_mode must be one of {CFC_MODES}. Got {self.cfc_mode!r}.")
        if self.hidden_size < 1:
            raise ValueError(f"hidden_size must be positive. Got {self.hidden_size}.")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive. Got {self.fps}.")
        if self.ncp_output_size is not None and self.head != "cfc":
            raise ValueError(f"ncp_output_size needs head='cfc'. Got head={self.head!r}.")
        self.state_indices = [int(i) for i in self.state_indices]
        if any(i < 0 for i in self.state_indices) or len(set(self.state_indices)) != len(self.state_indices):
            raise ValueError(f"state_indices must be distinct non-negative indices. Got {self.state_indices}.")
        self.action_low = [float(v) for v in self.action_low]
        self.action_high = [float(v) for v in self.action_high]
        if len(self.action_low) != self.action_dim or len(self.action_high) != self.action_dim:
            raise ValueError(
                f"action_low and action_high must have action_dim={self.action_dim} entries. "
                f"Got {len(self.action_low)} and {len(self.action_high)}."
            )
        if any(lo >= hi for lo, hi in zip(self.action_low, self.action_high, strict=True)):
            raise ValueError(
                f"action_low must be below action_high everywhere. Got {self.action_low} and {self.action_high}."
            )

        if self.action_head not in ACTION_HEADS:
            raise ValueError(f"action_head must be one of {ACTION_HEADS}. Got {self.action_head!r}.")
        if self.action_bins < 3:
            raise ValueError(f"action_bins must be >= 3. Got {self.action_bins}.")
        if self.bin_decode_window < 0:
            raise ValueError(f"bin_decode_window must be >= 0. Got {self.bin_decode_window}.")

    @property
    def dt(self) -> float:
        """Default elapsed time per step in seconds."""
        return 1.0 / self.fps

    def to_dict(self) -> dict:
        """JSON-ready dict (tuples become lists)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> GuardianConfig:
        """Inverse of :meth:`to_dict`; unknown fields are an error naming them, a field of the
        wrong type (:data:`FIELD_KINDS`) one naming the field and its value."""
        if not isinstance(data, dict):
            raise TypeError(f"data must be a dict of config fields. Got {type(data).__name__}.")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"config has unknown fields {unknown}; known fields are {sorted(names)}.")
        return cls(**data)
