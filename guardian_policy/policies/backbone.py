"""Convolutional backbone that keeps its activations for VisualBackProp.

``(filters, kernel, stride[, padding])`` per layer, each followed by ReLU, then flatten and
a dense layer. The post-ReLU maps of the pass that produced the action are returned with
the features, so saliency costs no second forward pass.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

ConvSpec = tuple[int, int, int] | tuple[int, int, int, int]

#: Layer lists of the two presets. ``canyon``: three layers for small raycast images
#: (3x19x33 by default). ``drone``: the five layers of the CfC drone-navigation work the
#: paper builds on (Chahine et al. 2023), for 3x144x256 RGB.
PRESETS: dict[str, dict] = {
    "canyon": {"conv_layers": [(16, 5, 1), (32, 3, 2), (32, 3, 1)], "dense_units": 64},
    "drone": {
        "conv_layers": [(24, 5, 2), (36, 5, 2), (48, 5, 2), (64, 3, 1), (16, 3, 2)],
        "dense_units": 128,
    },
}


def conv_output_size(size: tuple[int, int], convs: Sequence[nn.Conv2d]) -> tuple[int, int]:
    """Spatial size after ``convs`` for an input of ``size = (H, W)``."""
    h, w = size
    for c in convs:
        (kh, kw), (sh, sw), (ph, pw) = c.kernel_size, c.stride, c.padding
        h = (h + 2 * ph - kh) // sh + 1
        w = (w + 2 * pw - kw) // sw + 1
    return h, w


class ConvBackbone(nn.Module):
    """Conv stack -> flatten -> dense, returning the features and every conv activation.

    Args:
        image_shape: ``(C, H, W)`` of the observations.
        conv_layers: ``(filters, kernel, stride[, padding])`` per layer.
        dense_units: width of the dense layer after flatten.

    Shapes:
        input (N, C, H, W) -> features (N, dense_units), activations
        ``[(N, C_l, H_l, W_l) for each layer]``.
    """

    def __init__(
        self,
        image_shape: Sequence[int],
        conv_layers: Sequence[Sequence[int]],
        dense_units: int,
    ) -> None:
        super().__init__()
        if len(image_shape) != 3:
            raise ValueError(f"image_shape must be (C, H, W). Got {tuple(image_shape)}.")
        if len(conv_layers) == 0:
            raise ValueError("conv_layers must list at least one (filters, kernel, stride).")
        channels = int(image_shape[0])
        convs = []
        for i, spec in enumerate(conv_layers):
            if len(spec) not in (3, 4) or any(int(v) < 0 for v in spec) or min(spec[:3]) < 1:
                raise ValueError(
                    f"conv_layers[{i}] must be (filters, kernel, stride[, padding]) with positive "
                    f"filters, kernel and stride. Got {tuple(spec)}."
                )
            filters, kernel, stride = (int(v) for v in spec[:3])
            padding = int(spec[3]) if len(spec) == 4 else 0
            convs.append(nn.Conv2d(channels, filters, kernel, stride=stride, padding=padding))
            channels = filters
        self.convs = nn.ModuleList(convs)
        self.image_shape = tuple(int(s) for s in image_shape)
        h, w = conv_output_size(self.image_shape[1:], self.convs)
        if h < 1 or w < 1:
            raise ValueError(
                f"conv_layers {list(map(tuple, conv_layers))} reduce image_shape "
                f"{self.image_shape} to nothing ({h}x{w}). Use fewer or smaller-stride layers."
            )
        self.dense = nn.Linear(channels * h * w, dense_units)
        self.output_size = int(dense_units)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``images`` (N, C, H, W) -> ``(features (N, D), activations per conv layer)``."""
        activations = []
        x = images
        for conv in self.convs:
            x = torch.relu(conv(x))
            activations.append(x)
        return torch.relu(self.dense(x.flatten(1))), activations
