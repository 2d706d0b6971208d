"""Policies: conv backbone -> dense -> CfC (or LSTM) as TorchRL modules."""

from guardian_policy.policies.backbone import PRESETS, ConvBackbone
from guardian_policy.policies.configuration_guardian import GuardianConfig
from guardian_policy.policies.modeling_guardian import (
    GuardianPolicy,
    available_pretrained,
    resolve_pretrained,
)
from guardian_policy.policies.recurrent import (
    CfCCore,
    CfCModule,
    LSTMCellModule,
    LSTMCore,
    RecurrentModule,
)

__all__ = [
    "PRESETS",
    "CfCCore",
    "CfCModule",
    "ConvBackbone",
    "GuardianConfig",
    "GuardianPolicy",
    "LSTMCellModule",
    "LSTMCore",
    "RecurrentModule",
    "available_pretrained",
    "resolve_pretrained",
]
