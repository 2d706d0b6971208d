"""Recurrent heads as TorchRL TensorDict modules: CfC (the guardian's) and LSTM (the baseline).

Both follow :class:`torchrl.modules.LSTMModule`'s conventions so that they drop into TorchRL
rollouts and collectors unchanged:

- ``in_keys = [x, "recurrent_state", "is_init"]`` and
  ``out_keys = [y, ("next", "recurrent_state")]``; an optional ``"dt"`` entry gives the
  elapsed time of each step (seconds, shape ``(*batch, 1)``), else ``default_dt`` is used;
- sequential mode (one step per call, the default) and recurrent mode (whole sequences of
  shape ``(*batch, T, ...)``) chosen by :class:`torchrl.modules.set_recurrent_mode`;
- a step whose ``is_init`` is True starts from the zero state, in both modes, so no state
  leaks across episode boundaries inside a sequence;
- :meth:`make_tensordict_primer` builds the environment-side spec of the state.

Unlike TorchRL, the state is a single tensor per module (the LSTM stores ``[h, c]``
concatenated) so that every head shares one key and one primer.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch
from ncps.torch import CfCCell, WiredCfCCell
from ncps.wirings import AutoNCP
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs.transforms import TensorDictPrimer
from torchrl.modules import recurrent_mode as _global_recurrent_mode

from guardian_policy.keys import DT_KEY, IS_INIT_KEY, RECURRENT_STATE_KEY
from guardian_policy.utils.checks import check_range, check_tensor

NestedKey = str | tuple[str, ...]

CFC_MODES = ("default", "no_gate", "pure")


def resolve_recurrent_mode(default: bool | None) -> bool:
    """The mode in force: the ``set_recurrent_mode`` context if any, else ``default``."""
    mode = _global_recurrent_mode()
    return bool(default) if mode is None else bool(mode)


class RecurrentCore(nn.Module):
    """A cell unrolled over time with resets: the pure-tensor part shared by every head.

    Subclasses implement :meth:`step`; :meth:`unroll` handles time, resets and elapsed time.
    """

    input_size: int
    state_size: int
    output_size: int

    def step(
        self, x: torch.Tensor, state: torch.Tensor, dt: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step. ``x`` (B, D_in), ``state`` (B, S), ``dt`` (B, 1) -> (y (B, D_out), state (B, S))."""
        raise NotImplementedError

    def unroll(
        self,
        x: torch.Tensor,
        state: torch.Tensor | None,
        is_init: torch.Tensor | None,
        dt: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Run a batch of sequences.

        Args:
            x: inputs, shape (B, T, D_in).
            state: state before the first step, (B, S); ``None`` means zeros.
            is_init: (B, T) bool; where True the step starts from the zero state.
            dt: elapsed time of each step in seconds, (B, T, 1).

        Returns:
            ``(y, states)``: outputs (B, T, D_out) and the state after each step (B, T, S).
        """
        batch, steps = x.shape[:2]
        if state is None:
            state = x.new_zeros(batch, self.state_size)
        ys, states = [], []
        for t in range(steps):
            if is_init is not None:
                # zero the state where an episode starts, keep it elsewhere
                state = state * (~is_init[:, t]).unsqueeze(-1).to(state.dtype)
            y, state = self.step(x[:, t], state, dt[:, t])
            ys.append(y)
            states.append(state)
        return torch.stack(ys, 1), torch.stack(states, 1)


class CfCCore(RecurrentCore):
    """Closed-form continuous-time cell (Hasani et al. 2022) through ``ncps``.

    The paper's equation, with ``f``, ``g``, ``h`` sharing a backbone and the elapsed
    time ``t`` entering the gate::

        z(t) = sigma(-f(x, I) t) * g(x, I) + (1 - sigma(-f(x, I) t)) * h(x, I)

    ``ncps`` writes the gate as ``t_interp = sigmoid(time_a(x) * t + time_b(x))``. Modes:
    ``default`` (gated, as above), ``no_gate`` (``g + t_interp * h``), ``pure`` (the
    direct closed-form solution without ``g``/``h`` heads).

    Args:
        input_size: features per step.
        hidden_size: number of CfC units (the state size); with ``ncp_output_size`` the
            number of NCP neurons.
        mode: one of ``CFC_MODES``.
        backbone_units: width of the shared backbone of ``f``, ``g``, ``h``.
        backbone_layers: depth of that backbone.
        ncp_output_size: if set, use a sparse ``AutoNCP`` wiring with this many motor
            neurons (the output), instead of a fully connected cell.
        seed: seed of the NCP wiring's random connectivity.
    """

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        *,
        mode: Literal["default", "no_gate", "pure"] = "default",
        backbone_units: int = 64,
        backbone_layers: int = 1,
        ncp_output_size: int | None = None,
        seed: int = 22222,
    ) -> None:
        super().__init__()
        if mode not in CFC_MODES:
            raise ValueError(f"mode must be one of {CFC_MODES}. Got {mode!r}.")
        self.input_size = int(input_size)
        self.state_size = int(hidden_size)
        if ncp_output_size is None:
            self.cell: nn.Module = CfCCell(
                input_size,
                hidden_size,
                mode=mode,
                backbone_units=backbone_units,
                backbone_layers=backbone_layers,
            )
            self.output_size = self.state_size
        else:
            if not 0 < ncp_output_size < hidden_size - 2:
                raise ValueError(
                    "ncp_output_size must be in (0, hidden_size - 2) for an AutoNCP wiring. "
                    f"Got ncp_output_size={ncp_output_size}, hidden_size={hidden_size}."
                )
            wiring = AutoNCP(hidden_size, ncp_output_size, seed=seed)
            self.cell = WiredCfCCell(input_size, wiring, mode=mode)
            self.output_size = int(ncp_output_size)

    def step(
        self, x: torch.Tensor, state: torch.Tensor, dt: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        # ncps issue #81: timespans must be (B, 1); a (B,) vector broadcasts wrongly.
        return self.cell(x, state, dt.reshape(-1, 1))


class LSTMCore(RecurrentCore):
    """An LSTM cell (Hochreiter & Schmidhuber 1997), the paper's comparison baseline.

    The state is ``[h, c]`` concatenated, shape (B, 2 * hidden_size). Elapsed time is
    ignored: an LSTM has no notion of it, which is part of what the paper compares.
    """

    def __init__(self, input_size: int, hidden_size: int) -> None:
        super().__init__()
        self.input_size = int(input_size)
        self.output_size = int(hidden_size)
        self.state_size = 2 * int(hidden_size)
        self.cell = nn.LSTMCell(input_size, hidden_size)

    def step(
        self, x: torch.Tensor, state: torch.Tensor, dt: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state.chunk(2, dim=-1)
        h, c = self.cell(x, (h, c))
        return h, torch.cat([h, c], dim=-1)


def read_sequence(
    tensordict: TensorDictBase,
    key: NestedKey,
    *,
    recurrent: bool,
    feature_shape: Sequence[int | None],
    default_dt: float,
    check: bool = True,
    state_key: NestedKey = RECURRENT_STATE_KEY,
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None, torch.Tensor, torch.Size]:
    """Read ``key``, the state (under ``state_key``), ``is_init`` and ``dt`` from a tensordict
    as (B, T, ...) tensors.

    In sequential mode the tensordict's batch is ``(*batch,)`` and T = 1; in recurrent mode
    its last batch dimension is time. Missing ``is_init`` means no reset, missing state means
    zeros, missing ``dt`` means ``default_dt``.

    Returns:
        ``(x (B, T, *feature_shape), state (B, S) or None, is_init (B, T) or None,
        dt (B, T, 1), batch_shape)`` where ``batch_shape`` is the tensordict's batch size.
    """
    batch_shape = tensordict.batch_size
    if recurrent and len(batch_shape) == 0:
        raise ValueError(
            "In recurrent mode the tensordict must have a time dimension: batch_size must be "
            f"(*batch, T). Got batch_size {tuple(batch_shape)}."
        )
    x = tensordict.get(key)
    name = str(key)
    if check:
        check_tensor(name, x, ndim=len(batch_shape) + len(feature_shape), shape=feature_shape)
    lead = batch_shape if len(batch_shape) else torch.Size([1])
    time = lead[-1] if recurrent else 1
    n = lead.numel() // time
    x = x.reshape(n, time, *x.shape[len(batch_shape):])

    state = tensordict.get(state_key, None)
    if state is not None:
        state = state.reshape(n, time, -1)[:, 0] if recurrent else state.reshape(n, -1)
    is_init = tensordict.get(IS_INIT_KEY, None)
    if is_init is not None:
        if check and is_init.numel() != n * time:
            raise ValueError(f"{IS_INIT_KEY} must have shape (*batch, 1) = {(*lead, 1)}, one flag a "
                             f"step. Got shape {tuple(is_init.shape)}.")
        is_init = is_init.reshape(n, time).bool()
    dt = tensordict.get(DT_KEY, None)
    if dt is None:
        dt = x.new_full((n, time, 1), default_dt)
    else:
        if check:
            check_tensor(DT_KEY, dt)
            if bool((dt < 0).any()):
                raise ValueError(f"{DT_KEY} must be non-negative seconds. Got min {float(dt.min())}.")
        dt = dt.reshape(n, time, 1).to(x.dtype)
    return x, state, is_init, dt, batch_shape


def write_sequence(tensor: torch.Tensor, batch_shape: torch.Size) -> torch.Tensor:
    """Inverse of :func:`read_sequence`'s reshape: (B, T, ...) -> (*batch_shape, ...)."""
    return tensor.reshape(*batch_shape, *tensor.shape[2:])


def state_primer(state_size: int, key: NestedKey = RECURRENT_STATE_KEY):
    """A :class:`torchrl.envs.TensorDictPrimer` that adds a zero state of ``state_size`` to the env."""
    return TensorDictPrimer({key: Unbounded(shape=(state_size,))}, expand_specs=True)


class RecurrentModule(TensorDictModuleBase):
    """A :class:`RecurrentCore` behind TensorDict keys, in TorchRL's sequential/recurrent modes.

    Args:
        core: the cell to unroll.

    Keyword Args:
        in_keys: ``[x, "recurrent_state", "is_init"]`` (``"is_init"`` is appended if missing).
        out_keys: ``[y, ("next", "recurrent_state")]``.
        default_dt: elapsed time per step when the tensordict has no ``"dt"`` (seconds).
        default_recurrent_mode: mode used outside a ``set_recurrent_mode`` context.
    """

    DEFAULT_IN_KEYS: list[NestedKey] = ["embed", RECURRENT_STATE_KEY, IS_INIT_KEY]
    DEFAULT_OUT_KEYS: list[NestedKey] = ["features", ("next", RECURRENT_STATE_KEY)]

    def __init__(
        self,
        core: RecurrentCore,
        *,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        default_dt: float = 0.05,
        default_recurrent_mode: bool | None = None,
    ) -> None:
        super().__init__()
        in_keys = list(self.DEFAULT_IN_KEYS if in_keys is None else in_keys)
        out_keys = list(self.DEFAULT_OUT_KEYS if out_keys is None else out_keys)
        if IS_INIT_KEY not in in_keys:
            in_keys.append(IS_INIT_KEY)
        if len(in_keys) != 3 or in_keys[1] != RECURRENT_STATE_KEY:
            raise ValueError(
                f"in_keys must be [x, {RECURRENT_STATE_KEY!r}, {IS_INIT_KEY!r}]. Got {in_keys}."
            )
        if len(out_keys) != 2 or tuple(out_keys[1]) != ("next", RECURRENT_STATE_KEY):
            raise ValueError(f"out_keys must be [y, ('next', {RECURRENT_STATE_KEY!r})]. Got {out_keys}.")
        self.in_keys = in_keys
        self.out_keys = out_keys
        self.core = core
        self.default_dt = check_range("default_dt", default_dt, 0.0, low_open=True)
        self._recurrent_mode = default_recurrent_mode

    @property
    def recurrent_mode(self) -> bool:
        """True when whole sequences are processed (see ``torchrl.modules.set_recurrent_mode``)."""
        return resolve_recurrent_mode(self._recurrent_mode)

    def make_tensordict_primer(self):
        """The env-side spec of the zero state (a :class:`torchrl.envs.TensorDictPrimer`)."""
        return state_primer(self.core.state_size)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        x, state, is_init, dt, batch_shape = read_sequence(
            tensordict,
            self.in_keys[0],
            recurrent=self.recurrent_mode,
            feature_shape=(self.core.input_size,),
            default_dt=self.default_dt,
        )
        y, states = self.core.unroll(x, state, is_init, dt)
        tensordict.set(self.out_keys[0], write_sequence(y, batch_shape))
        tensordict.set(self.out_keys[1], write_sequence(states, batch_shape))
        return tensordict


class CfCModule(RecurrentModule):
    """CfC recurrent head as a TorchRL module (see :class:`CfCCore` for the equation).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import set_recurrent_mode
        >>> m = CfCModule(input_size=8, hidden_size=16, in_keys=["embed", "recurrent_state"])
        >>> td = TensorDict({"embed": torch.randn(4, 8), "is_init": torch.ones(4, 1, dtype=torch.bool)}, [4])
        >>> m(td)["next", "recurrent_state"].shape
        torch.Size([4, 16])
        >>> seq = TensorDict({"embed": torch.randn(4, 10, 8)}, [4, 10])
        >>> with set_recurrent_mode(True):
        ...     m(seq)["features"].shape
        torch.Size([4, 10, 16])
    """

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        *,
        mode: Literal["default", "no_gate", "pure"] = "default",
        backbone_units: int = 64,
        backbone_layers: int = 1,
        ncp_output_size: int | None = None,
        **kwargs,
    ) -> None:
        core = CfCCore(
            input_size,
            hidden_size,
            mode=mode,
            backbone_units=backbone_units,
            backbone_layers=backbone_layers,
            ncp_output_size=ncp_output_size,
        )
        super().__init__(core, **kwargs)


class LSTMCellModule(RecurrentModule):
    """LSTM recurrent head with the same keys and state handling as :class:`CfCModule`."""

    def __init__(self, input_size: int, hidden_size: int, **kwargs) -> None:
        super().__init__(LSTMCore(input_size, hidden_size), **kwargs)
