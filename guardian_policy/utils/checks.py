"""Argument checks with messages that name the argument, what was expected and what came.

Every public function of the package validates its inputs through these helpers so that
messages look the same everywhere: ``"<name> must be <expected>. Got <received>."``
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np
import torch


def _fmt_shape(shape: Sequence[int | None | str]) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"


def check_tensor(
    name: str,
    value: object,
    *,
    ndim: int | Sequence[int] | None = None,
    shape: Sequence[int | None] | None = None,
    floating: bool = True,
    finite: bool = True,
    nonempty: bool = True,
) -> torch.Tensor:
    """Check that ``value`` is a tensor of the expected rank, trailing shape and dtype.

    Args:
        name: the argument's name as the caller knows it (``"observation"``).
        value: what was passed.
        ndim: accepted number(s) of dimensions.
        shape: expected trailing shape; ``None`` entries match any size.
        floating: require a floating dtype.
        finite: reject NaN and inf.
        nonempty: reject tensors with zero elements (an empty batch).

    Returns:
        ``value`` itself, unchanged.

    Raises:
        TypeError: ``value`` is not a tensor or has the wrong dtype.
        ValueError: wrong rank, shape, an empty batch or non-finite entries.
    """
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor. Got {type(value).__name__}.")
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if value.ndim not in allowed:
            want = " or ".join(str(a) for a in allowed)
            raise ValueError(
                f"{name} must have {want} dimensions"
                + (f" ending in {_fmt_shape(shape)}" if shape is not None else "")
                + f". Got shape {tuple(value.shape)}."
            )
    if shape is not None:
        tail = tuple(value.shape[value.ndim - len(shape) :]) if value.ndim >= len(shape) else None
        if tail is None or any(s is not None and s != t for s, t in zip(shape, tail, strict=True)):
            raise ValueError(
                f"{name} must have shape (..., {_fmt_shape(shape)[1:-1]}). "
                f"Got shape {tuple(value.shape)}."
            )
    if floating and not value.is_floating_point():
        raise TypeError(f"{name} must have a floating dtype (float32 or float64). Got {value.dtype}.")
    if nonempty and value.numel() == 0:
        raise ValueError(f"{name} must not be empty. Got shape {tuple(value.shape)}.")
    if finite:
        check_finite(name, value)
    return value


#: dtypes whose CPU tensors are checked in numpy: at control-loop sizes (a few to a few
#: thousand entries) torch's isfinite and reduction cost 2-4x numpy's pass (~7-12 us against
#: ~3 us), and a control step checks about ten tensors
_NUMPY_FLOATS = (torch.float16, torch.float32, torch.float64)


def _numpy_view(value: torch.Tensor) -> np.ndarray | None:
    if value.device.type != "cpu" or value.dtype not in _NUMPY_FLOATS or value.numel() == 0:
        return None
    try:
        return value.detach().numpy()
    except (RuntimeError, TypeError):  # a tensor subclass or transform numpy cannot view
        return None


def all_finite(value: torch.Tensor) -> bool:
    """Whether every entry of ``value`` is finite (True for integer and bool tensors)."""
    if not value.is_floating_point():
        return True
    a = _numpy_view(value)
    return bool(np.isfinite(a).all()) if a is not None else bool(torch.isfinite(value).all())


def finite_rows(value: torch.Tensor, batch_dims: int) -> torch.Tensor:
    """``(*value.shape[:batch_dims])`` bool on ``value``'s device: True where every entry
    of that row (the dimensions after the first ``batch_dims``) is finite."""
    shape = tuple(value.shape[:batch_dims])
    if not value.is_floating_point():
        return torch.ones(shape, dtype=torch.bool, device=value.device)
    if batch_dims >= value.ndim:
        return torch.isfinite(value)
    a = _numpy_view(value)
    if a is None:
        return torch.isfinite(value).flatten(batch_dims).all(-1)
    return torch.from_numpy(np.asarray(np.isfinite(a).reshape(*shape, -1).all(-1)))


def value_range(value: torch.Tensor) -> tuple[float, float]:
    """``(min, max)`` of a nonempty floating ``value`` as floats (NaN where it holds NaN)."""
    a = _numpy_view(value)
    if a is None:
        return float(value.min()), float(value.max())
    return float(a.min()), float(a.max())


def check_finite(name: str, value: torch.Tensor) -> torch.Tensor:
    """Raise ``ValueError`` naming ``name`` if ``value`` holds NaN or inf."""
    if not all_finite(value):
        n_bad = int((~torch.isfinite(value)).sum())
        raise ValueError(
            f"{name} must be finite. Got {n_bad} NaN or inf entries in a tensor of shape "
            f"{tuple(value.shape)}."
        )
    return value


def check_range(name: str, value: float, low: float | None = None, high: float | None = None,
                *, low_open: bool = False) -> float:
    """Check a scalar lies in ``[low, high]`` (or ``(low, high]`` with ``low_open``)."""
    v = float(value)
    if v != v:
        raise ValueError(f"{name} must be a number. Got NaN.")
    if low is not None and (v < low or (low_open and v == low)):
        bracket = "(" if low_open else "["
        raise ValueError(f"{name} must be in {bracket}{low}, {high if high is not None else 'inf'}]. Got {value}.")
    if high is not None and v > high:
        raise ValueError(f"{name} must be at most {high}. Got {value}.")
    return v


def check_real(name: str, value: object, low: float | None = None, high: float | None = None,
               *, low_open: bool = False, finite: bool = True) -> float:
    """:func:`check_range` for a value that must be a real number, returned as float.

    Strings and bools are refused although ``float()`` takes them: a setting that arrives
    as text must fail where it is given, not at the first comparison that uses it.
    ``finite`` also refuses inf (NaN always fails).

    Raises:
        TypeError: ``value`` is not a real number.
        ValueError: ``value`` is NaN, out of range, or inf with ``finite``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number. Got {type(value).__name__} {value!r}.")
    v = check_range(name, value, low, high, low_open=low_open)
    if finite and not math.isfinite(v):
        raise ValueError(f"{name} must be finite. Got {value}.")
    return v


def check_action(action: object, names: Sequence[str]) -> np.ndarray:
    """An env action as a float64 array of ``len(names)`` finite entries.

    Raises:
        ValueError: the shape is not ``(len(names),)`` or an entry is NaN/inf.
    """

    a = np.asarray(action, dtype=np.float64)
    if a.shape != (len(names),):
        raise ValueError(f"action must have shape ({len(names)},) = ({', '.join(names)}). Got shape {a.shape}.")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite. Got {a.tolist()}.")
    return a
