"""Attention: VisualBackProp saliency, weighted centers, gaze maps."""

from guardian_policy.attention.centers import attention_center, attention_distance
from guardian_policy.attention.gaze import gaze_to_map
from guardian_policy.attention.visual_backprop import gradient_saliency, visual_backprop

__all__ = [
    "attention_center",
    "attention_distance",
    "gaze_to_map",
    "gradient_saliency",
    "visual_backprop",
]
