"""Small helpers shared by every layer (argument checks)."""

from guardian_policy.utils.checks import check_finite, check_range, check_tensor

__all__ = ["check_finite", "check_range", "check_tensor"]
