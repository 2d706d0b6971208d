"""Baseline intervention gates: who flies, decided without attention.

The experiment compares the paper's attention-gated switch
(:class:`~guardian_policy.coop.switch.InterventionSwitch`) with gates that produce the
same signal ``I`` from something else:

- :class:`TimeToCollisionGate`: the prior-work "risk filter", ``I = 1`` while the time to
  collision along the nose is below a threshold (hysteresis and minimum dwell optional);
- :class:`ObstacleTimeToCollisionGate`: the same filter where the env lists the obstacles
  near the vehicle instead of giving a depth image (ForestTarget's ``info["obstacles"]``);
- :class:`RandomGate`: interventions at random with a given long-run rate and mean
  duration; the control that tells whether attention carries information at all;
- :class:`ConstantGate`: a fixed ``I``, which turns the cooperative QP into a fixed-weight
  linear blend (:func:`blend_to_intervention` gives the ``I`` of a blend).

Every gate is a decider as the switch is (:mod:`~guardian_policy.coop.decision`): its
per-flight state, the *carry* (a dict of ``(B,)`` tensors named by the gate's
``CARRY_SPEC``, all zeros at the start), is passed in and handed back, so
:class:`~guardian_policy.coop.SharedAutonomyPolicy` carries it in the tensordict as it
carries the recurrent state::

    decision = gate.decide(inputs, carry)            # DecisionInputs, carry or None -> Decision
    I, carry = gate.intervene(observation, state, carry)   # the same, from what a gate reads:
                                                     # (B, C, H, W), (B, S) or None -> (B,), carry

``I`` has the observation's dtype and device; a decision's reason is ``SwitchReason.GATE``.
For use on its own a gate also keeps a carry of its own: ``I = gate.step(observation,
state)`` decides and keeps it, ``gate.reset(mask)`` restarts the masked flights (the batch
size is fixed by the first ``step``; ``reset()`` without a mask frees it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from guardian_policy.coop.decision import (
    Decision,
    DecisionInputs,
    check_carry,
    initial_carry,
    restart_carry,
)
from guardian_policy.coop.switch import SwitchReason
from guardian_policy.utils.checks import check_range, check_tensor

__all__ = [
    "ConstantGate",
    "ObstacleTimeToCollisionGate",
    "RandomGate",
    "TimeToCollisionGate",
    "blend_to_intervention",
    "central_window",
    "obstacle_time_to_collision",
    "time_to_collision",
]

#: Default half-angle (degrees) of the cone around the nose whose rays
#: :class:`TimeToCollisionGate` watches; see its docstring for why.
DEFAULT_CONE_DEG = 10.0


# ---------------------------------------------------------------------------- helpers


def _check_positive(name: str, value: float) -> float:
    v = check_range(name, value, 0.0, None, low_open=True)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite positive number. Got {value}.")
    return v


def _check_nonnegative(name: str, value: float) -> float:
    v = check_range(name, value, 0.0)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number >= 0. Got {value}.")
    return v


def _check_mask(mask: torch.Tensor, batch_size: int | None) -> None:
    check_tensor("mask", mask, ndim=1, floating=False)
    if mask.dtype != torch.bool or (batch_size is not None and mask.shape[0] != batch_size):
        want = "(B,)" if batch_size is None else f"({batch_size},)"
        raise ValueError(f"mask must be a bool tensor of shape {want}. "
                         f"Got {mask.dtype} of shape {tuple(mask.shape)}.")


class _BatchedGate:
    """The carry contract shared by the gates, and the own carry of :meth:`step`.

    Subclasses set ``CARRY_SPEC`` and implement :meth:`intervene`.
    """

    CARRY_SPEC: dict[str, torch.dtype] = {}
    image: bool = True  # whether intervene reads a (B, C, H, W) image or only the batch

    def __init__(self) -> None:
        self._carry: dict[str, torch.Tensor] | None = None
        self._B: int | None = None

    @property
    def batch_size(self) -> int | None:
        """Batch size of the own carry (None before the first :meth:`step`)."""
        return self._B

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Restart the own carry: all flights (``mask=None``) or those where ``mask`` ``(B,)`` is True."""
        if mask is not None:
            _check_mask(mask, self._B)
        if mask is None or self._B is None:
            self._B = self._carry = None
            return
        if self._carry is not None:
            self._carry = restart_carry(self._carry, mask)

    def step(self, observation: torch.Tensor, state: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`intervene` on the gate's own carry, kept for the next call.

        Returns:
            ``I`` ``(B,)``.
        """
        B = self._check_inputs(observation, state)
        if self._B is not None and B != self._B:
            raise ValueError(f"observation must have batch size {self._B} (the gate's carry); "
                             f"call reset() to change it. Got {B}.")
        I, self._carry = self.intervene(observation, state, self._carry)
        self._B = B
        return I

    __call__ = step

    def decide(self, inputs: DecisionInputs, carry: dict[str, torch.Tensor] | None) -> Decision:
        """:meth:`intervene` as a :class:`~guardian_policy.coop.decision.Decider` (from the
        inputs' observation and state; the attention centers are not read)."""
        I, carry = self.intervene(inputs.observation, inputs.state, carry)
        reason = torch.full(I.shape, int(SwitchReason.GATE), dtype=torch.int64, device=I.device)
        return Decision(I, reason, carry)

    def intervene(self, observation: torch.Tensor, state: torch.Tensor | None,
                  carry: dict[str, torch.Tensor] | None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """One control step from ``carry`` (None: every flight starts); returns ``(I (B,), carry)``."""
        raise NotImplementedError

    def _check_inputs(self, observation: torch.Tensor, state: torch.Tensor | None) -> int:
        if self.image:
            check_tensor("observation", observation, ndim=4)
        else:
            check_tensor("observation", observation, ndim=(1, 2, 3, 4), finite=False)
        B = observation.shape[0]
        if state is not None:
            check_tensor("state", state, ndim=2, finite=False)
            if state.shape[0] != B or state.shape[1] < 1:
                raise ValueError(f"state must have shape ({B}, S) with S >= 1. "
                                 f"Got shape {tuple(state.shape)}.")
        return B

    def _start(self, carry: dict[str, torch.Tensor] | None, B: int, device: torch.device
               ) -> dict[str, torch.Tensor]:
        """``carry`` checked, or the start when None."""
        if carry is None:
            return initial_carry(self.CARRY_SPEC, B, device)
        check_carry(carry, self.CARRY_SPEC, B, f"what {type(self).__name__}.intervene returned")
        return carry


# ----------------------------------------------------------------- time to collision


def central_window(height: int, width: int, rows_frac: float, cols_frac: float
                   ) -> tuple[slice, slice]:
    """The central ``rows_frac x cols_frac`` part of an ``(H, W)`` image as two slices.

    The window keeps the image's symmetry: its size is ``round(frac * size)`` (at least
    1), grown by one where needed so that equal margins remain on both sides.
    """
    out = []
    for name, size, frac_name, frac in (("height", height, "rows_frac", rows_frac),
                                        ("width", width, "cols_frac", cols_frac)):
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"{name} must be a positive integer. Got {size!r}.")
        f = check_range(frac_name, frac, 0.0, 1.0, low_open=True)
        n = max(1, round(f * size))
        if (size - n) % 2:
            n += 1  # centered: equal margins on both sides
        n = min(n, size)
        start = (size - n) // 2
        out.append(slice(start, start + n))
    return out[0], out[1]


def _cone_slice(size: int, fov: float, cone: float) -> slice:
    """Rays within ``cone`` degrees of the axis of ``size`` rays spread over ``fov`` degrees
    (``np.linspace(-fov/2, fov/2, size)`` as the ray caster lays them out)."""
    if size == 1:
        return slice(0, 1)
    spacing = fov / (size - 1)
    # Ray k sits at (k - (size - 1) / 2) * spacing; keep |angle| <= cone, at least the
    # center ray (or the central pair for an even size).
    half = (size - 1) / 2
    k = math.floor(cone / spacing + half + 1e-9)  # last index inside
    k = min(max(k, math.ceil(half)), size - 1)
    return slice(size - 1 - k, k + 1)


def time_to_collision(observation: torch.Tensor, speed: torch.Tensor | float,
                      max_range: float, window: tuple[slice, slice] | None = None
                      ) -> torch.Tensor:
    """Time to the nearest hit of the ray image within ``window``, at ``speed``.

    Channel 0 of the CanyonRun ray image is ``1 - distance / max_range`` of the first hit,
    0 where nothing is hit, so the nearest hit is the largest value:
    ``distance = (1 - max) * max_range`` and ``TTC = distance / speed``.

    Args:
        observation: ``(B, C, H, W)`` ray images, channel 0 the depth channel.
        speed: closing speed (m/s), a number or ``(B,)``.
        max_range: ray length of the image (m).
        window: ``(rows, cols)`` slices of the image to look at (None: all of it).

    Returns:
        ``(B,)`` seconds, in the observation's dtype; ``inf`` where nothing is hit within
        the window or where ``speed <= 0`` (not closing).
    """
    check_tensor("observation", observation, ndim=4)
    B = observation.shape[0]
    max_range = _check_positive("max_range", max_range)
    if window is None:
        window = (slice(None), slice(None))
    if not (isinstance(window, tuple) and len(window) == 2
            and all(isinstance(s, slice) for s in window)):
        raise TypeError(f"window must be a (rows, cols) tuple of slices or None. Got {window!r}.")
    depth = observation[:, 0, window[0], window[1]]  # (B, h, w)
    if depth.numel() == 0:
        raise ValueError(f"window must select at least one pixel of an image of shape "
                         f"{tuple(observation.shape[-2:])}. Got {window!r}.")
    nearest = depth.reshape(B, -1).amax(dim=1)  # (B,), 0: nothing hit
    if isinstance(speed, torch.Tensor):
        check_tensor("speed", speed, ndim=(0, 1))
        if speed.ndim == 1 and speed.shape[0] != B:
            raise ValueError(f"speed must be a number or have shape ({B},). "
                             f"Got shape {tuple(speed.shape)}.")
        v = speed.to(device=observation.device, dtype=observation.dtype)
    else:
        s = float(speed)
        if not math.isfinite(s):
            raise ValueError(f"speed must be finite. Got {speed}.")
        v = torch.full((B,), s, device=observation.device, dtype=observation.dtype)
    v = v.expand(B)
    distance = (1.0 - nearest) * max_range
    inf = torch.full_like(distance, math.inf)
    closing = v > 0
    ttc = distance / torch.where(closing, v, torch.ones_like(v))
    return torch.where((nearest > 0) & closing, ttc, inf)


class TimeToCollisionGate(_BatchedGate):
    """The prior-work risk filter: the guardian flies while a collision is near.

    ``TTC = d / v``, ``d`` the distance of the nearest hit among the rays of a central
    window of the ray image (the cone the aircraft flies into) and ``v`` the airspeed
    (``state[:, 0] * cruise_speed``, CanyonRun's ``state[0]`` being airspeed over cruise
    speed; ``cruise_speed`` when no state is given). ``I = 1`` when ``TTC < threshold_s``;
    with hysteresis it is given back only when ``TTC > threshold_s + hysteresis_s``, and a
    decision is held at least ``min_dwell_s`` (in steps of ``dt``) before it may flip.

    The default window is the rays within ``cone_deg = 10`` degrees of the nose, per axis.
    Why: the flight path lies inside it (the F-16 trims at 4.5 deg angle of attack, so the
    velocity sits that far below the nose), and at a 2-3 s threshold and 110 m/s it spans
    +-40-60 m around the path, several wingspans, so obstacles on the path register; the
    canyon itself does not: wider rays meet the floor and walls of a straight canyon
    (100 m below, 60-150 m to the sides) at 500+ m, beyond any sensible threshold. On the
    default 19 x 33 image over 120 x 60 deg that is 7 rows (+-10 deg) x 5 columns
    (+-7.5 deg).

    Args:
        threshold_s: TTC below which the guardian intervenes (s).
        max_range: ray length of the image (m); CanyonRun's ``max_range``.
        cruise_speed: the aircraft's cruise speed (m/s); scales ``state[:, 0]``.
        fov_deg: ``(horizontal, vertical)`` field of view of the ray image (degrees).
        rows_frac, cols_frac: window as fractions of the image height / width
            (:func:`central_window`); None: the rays within ``cone_deg`` of the nose.
        cone_deg: half-angle of the default window (degrees).
        hysteresis_s: give control back only above ``threshold_s + hysteresis_s``.
        min_dwell_s: minimum time a decision is held (s).
        dt: control period (s).

    Attributes:
        last_ttc: ``(B,)`` the TTC of the last step (s), for logging.

    Examples:
        >>> import torch
        >>> gate = TimeToCollisionGate(2.0, max_range=800.0, cruise_speed=100.0)
        >>> obs = torch.zeros(2, 3, 19, 33)
        >>> obs[0, 0, 9, 16] = 1.0 - 150.0 / 800.0  # a hit 150 m ahead: TTC 1.5 s
        >>> gate.step(obs, None).tolist()
        [1.0, 0.0]
    """

    CARRY_SPEC = {"on": torch.bool, "dwell_left": torch.int64}
    """``"on"``: the guardian flies; ``"dwell_left"``: further steps on which a flip is
    still blocked by the minimum dwell (0: free to switch)."""

    def __init__(self, threshold_s: float, max_range: float, cruise_speed: float,
                 fov_deg: tuple[float, float] = (120.0, 60.0), rows_frac: float | None = None,
                 cols_frac: float | None = None, cone_deg: float = DEFAULT_CONE_DEG,
                 hysteresis_s: float = 0.0, min_dwell_s: float = 0.0, dt: float = 0.05) -> None:
        super().__init__()
        self.threshold_s = _check_positive("threshold_s", threshold_s)
        self.max_range = _check_positive("max_range", max_range)
        self.cruise_speed = _check_positive("cruise_speed", cruise_speed)
        try:
            fov = tuple(float(f) for f in fov_deg)
        except TypeError:
            raise TypeError(f"fov_deg must be a (horizontal, vertical) pair. Got {fov_deg!r}.") from None
        if len(fov) != 2 or not all(0.0 < f < 360.0 for f in fov):
            raise ValueError(f"fov_deg must be (horizontal, vertical) in (0, 360) degrees. "
                             f"Got {fov_deg!r}.")
        self.fov_deg = fov
        for name, frac in (("rows_frac", rows_frac), ("cols_frac", cols_frac)):
            if frac is not None:
                check_range(name, frac, 0.0, 1.0, low_open=True)
        self.rows_frac, self.cols_frac = rows_frac, cols_frac
        self.cone_deg = _check_positive("cone_deg", cone_deg)
        self.hysteresis_s = _check_nonnegative("hysteresis_s", hysteresis_s)
        self.min_dwell_s = _check_nonnegative("min_dwell_s", min_dwell_s)
        self.dt = _check_positive("dt", dt)
        self.dwell_steps = math.ceil(self.min_dwell_s / self.dt - 1e-9)
        self._windows: dict[tuple[int, int], tuple[slice, slice]] = {}
        self.last_ttc: torch.Tensor | None = None

    @classmethod
    def for_env(cls, env: Any, threshold_s: float, **kw: Any) -> TimeToCollisionGate:
        """A gate for a CanyonRun env (wrapped or not): ``max_range``, ``fov_deg``,
        ``cruise_speed`` and ``dt`` come from ``env.unwrapped``; ``kw`` may override them
        or set the other arguments."""
        u = getattr(env, "unwrapped", env)
        try:
            params = {"max_range": u.caster.max_range, "fov_deg": u.fov_deg,
                      "cruise_speed": u.aircraft.cruise_speed, "dt": u.dt}
        except AttributeError as e:
            raise TypeError(f"env must be a CanyonRun env (with caster.max_range, fov_deg, "
                            f"aircraft.cruise_speed and dt). Got {type(u).__name__}: {e}.") from None
        return cls(threshold_s, **{**params, **kw})

    def window(self, height: int, width: int) -> tuple[slice, slice]:
        """The ``(rows, cols)`` slices of an ``(H, W)`` ray image the gate looks at."""
        key = (height, width)
        if key not in self._windows:
            rows, cols = central_window(height, width, self.rows_frac or 1.0,
                                        self.cols_frac or 1.0)
            if self.rows_frac is None:
                rows = _cone_slice(height, self.fov_deg[1], self.cone_deg)
            if self.cols_frac is None:
                cols = _cone_slice(width, self.fov_deg[0], self.cone_deg)
            self._windows[key] = (rows, cols)
        return self._windows[key]

    def intervene(self, observation: torch.Tensor, state: torch.Tensor | None,
                  carry: dict[str, torch.Tensor] | None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Advance one control step.

        Args:
            observation: ``(B, C, H, W)`` ray images (channel 0 depth).
            state: ``(B, S)`` with ``state[:, 0]`` airspeed / cruise speed, or None.
            carry: the last step's carry (``CARRY_SPEC``), None: every flight starts.

        Returns:
            ``(I, carry)``: ``I`` ``(B,)`` in {0, 1}, the observation's dtype.
        """
        self._check_inputs(observation, state)
        if state is None:
            speed: torch.Tensor | float = self.cruise_speed
        else:
            speed = state[:, 0].to(observation.dtype) * self.cruise_speed
            # A missing airspeed must not switch the filter off: assume cruise.
            speed = torch.where(torch.isfinite(speed), speed,
                                torch.full_like(speed, self.cruise_speed))
        ttc = time_to_collision(observation, speed, self.max_range,
                                self.window(observation.shape[-2], observation.shape[-1]))
        on, carry = self._decide(ttc, carry)
        return on.to(observation.dtype), carry

    def _decide(self, ttc: torch.Tensor, carry: dict[str, torch.Tensor] | None
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``I`` ``(B,)`` bool from this step's time to collision ``(B,)``: threshold,
        hysteresis and minimum dwell (every TTC gate decides the same way), and the carry."""
        carry = self._start(carry, ttc.shape[0], ttc.device)
        on, dwell_left = carry["on"], carry["dwell_left"]
        # Hysteresis: the threshold depends on who flies now.
        want = torch.where(on, ~(ttc > self.threshold_s + self.hysteresis_s),
                           ttc < self.threshold_s)
        blocked = (want != on) & (dwell_left > 0)
        new_on = torch.where(blocked, on, want)
        # a flip starts a new dwell: blocked for the dwell_steps - 1 steps after it
        dwell_left = torch.where(new_on != on, torch.full_like(dwell_left, max(self.dwell_steps - 1, 0)),
                                 (dwell_left - 1).clamp_min(0))
        self.last_ttc = ttc
        return new_on, {"on": new_on, "dwell_left": dwell_left}


# ------------------------------------------------------- time to collision from obstacles


def obstacle_time_to_collision(position: Any, velocity: Any, obstacles: Any,
                               drone_radius: float, half_height: float = 0.0) -> float:
    """Time until a vehicle flying straight at ``velocity`` touches a listed obstacle or the ground.

    Obstacles are vertical cylinders (ForestTarget's trees, ``info["obstacles"]``): the
    vehicle's horizontal path ``p + v t`` meets obstacle ``k`` when its distance to the axis
    falls to ``extent_k + drone_radius``, i.e. the smallest ``t >= 0`` solving
    ``|p + v t - c_k| = extent_k + drone_radius`` (0 when already inside). The ground
    (``z = 0``) is met at ``(z - half_height) / -v_z`` while descending.

    Args:
        position: ``(3,)`` vehicle position (m), z up.
        velocity: ``(3,)`` world velocity (m/s).
        obstacles: ``(K, 3+)`` rows ``(x, y, extent, ...)``: axis (m) and horizontal extent
            (m) within the vehicle's height band; rows with extent <= 0 are ignored.
        drone_radius: the vehicle's collision radius (m).
        half_height: half the vehicle's collision height (m), for the ground.

    Returns:
        Seconds, ``inf`` when nothing is on the path.
    """
    p = np.asarray(position, dtype=np.float64).reshape(-1)
    v = np.asarray(velocity, dtype=np.float64).reshape(-1)
    obs = np.asarray(obstacles, dtype=np.float64)
    if p.shape != (3,) or v.shape != (3,) or not (np.isfinite(p).all() and np.isfinite(v).all()):
        raise ValueError(f"position and velocity must be finite (3,) vectors. Got shapes {p.shape}, {v.shape}.")
    if obs.ndim != 2 or (obs.size and obs.shape[1] < 3):
        raise ValueError(f"obstacles must have shape (K, 3+) rows (x, y, extent, ...). Got {obs.shape}.")
    r = _check_nonnegative("drone_radius", drone_radius)
    ttc = math.inf
    if v[2] < 0.0:
        ttc = max(0.0, p[2] - float(half_height)) / -v[2]
    rows = obs[obs[:, 2] > 0.0] if obs.size else obs.reshape(0, 3)
    if len(rows):
        rel = p[:2] - rows[:, :2]  # (K, 2)
        R = rows[:, 2] + r
        c = (rel ** 2).sum(1) - R ** 2  # < 0: inside
        if (c <= 0.0).any():
            return 0.0
        a = float(v[:2] @ v[:2])
        if a > 0.0:
            b = rel @ v[:2]  # half of the quadratic's b
            disc = b * b - a * c
            hit = (disc >= 0.0) & (b < 0.0)  # the path meets the circle, ahead
            if hit.any():
                t = (-b[hit] - np.sqrt(disc[hit])) / a
                ttc = min(ttc, float(t.min()))
    return float(ttc)


class ObstacleTimeToCollisionGate(TimeToCollisionGate):
    """The risk filter on a list of nearby obstacles (no depth image): ForestTarget's trees.

    ``TTC`` comes from :func:`obstacle_time_to_collision` on each flight's latest env info
    (``position``, ``velocity``, ``obstacles`` rows ``(x, y, extent, extent_widened)``,
    ``drone_radius``), which the caller hands over with :meth:`observe` before each
    :meth:`step`; the decision (threshold, hysteresis, dwell) is
    :class:`TimeToCollisionGate`'s. The extent used is column ``extent_column`` of the
    obstacles: 3 by default, ForestTarget's extent within the drone's height band widened
    by 0.5 m up and down, so that crowns just above or below the path count.

    Args:
        threshold_s: TTC below which the guardian intervenes (s).
        extent_column: the obstacles' column with the extent to test.
        half_height: the vehicle's half collision height (m), for the ground.
        hysteresis_s, min_dwell_s, dt: as :class:`TimeToCollisionGate`.

    Examples:
        >>> import numpy as np, torch
        >>> gate = ObstacleTimeToCollisionGate(2.0, dt=0.1)
        >>> tree = np.array([[5.0, 0.0, 0.3, 0.3]])  # 5 m ahead, 0.3 m trunk
        >>> gate.observe([{"position": np.array([0.0, 0, 2]), "velocity": np.array([3.0, 0, 0]),
        ...                "obstacles": tree, "drone_radius": 0.3}])
        >>> gate.step(torch.zeros(1, 3, 8, 8)).tolist()  # (5 - 0.6) / 3 = 1.47 s
        [1.0]
    """

    def __init__(self, threshold_s: float, *, extent_column: int = 3, half_height: float = 0.1,
                 hysteresis_s: float = 0.0, min_dwell_s: float = 0.0, dt: float = 0.1) -> None:
        super().__init__(threshold_s, max_range=1.0, cruise_speed=1.0, hysteresis_s=hysteresis_s,
                         min_dwell_s=min_dwell_s, dt=dt)
        if not (isinstance(extent_column, int) and extent_column >= 2):
            raise ValueError(f"extent_column must be an integer >= 2 (column 2 or later of the obstacles). "
                             f"Got {extent_column!r}.")
        self.extent_column = extent_column
        self.half_height = _check_nonnegative("half_height", half_height)
        self._ttc: torch.Tensor | None = None

    @classmethod
    def for_env(cls, env: Any, threshold_s: float, **kw: Any) -> ObstacleTimeToCollisionGate:
        """A gate for a ForestTarget env (wrapped or not): ``dt`` and the drone's
        ``half_height`` from ``env.unwrapped``; ``kw`` may override them."""
        u = getattr(env, "unwrapped", env)
        try:
            params = {"dt": float(u.dt), "half_height": float(u.drone.half_height)}
        except AttributeError as e:
            raise TypeError(f"env must be a ForestTarget env (with dt and drone.half_height). "
                            f"Got {type(u).__name__}: {e}.") from None
        return cls(threshold_s, **{**params, **kw})

    def observe(self, infos: Any) -> None:
        """Take each flight's latest env info (a list of B dicts) for the next :meth:`step`."""
        if isinstance(infos, dict) or not hasattr(infos, "__len__"):
            raise TypeError(f"infos must be a list of env info dicts, one per flight. Got {type(infos).__name__}.")
        ttc = []
        for i, info in enumerate(infos):
            missing = [k for k in ("position", "velocity", "obstacles") if k not in info]
            if missing:
                raise ValueError(f"infos[{i}] lacks {missing}: the gate needs ForestTarget's info "
                                 "(position, velocity, obstacles, drone_radius).")
            n = int(info.get("obstacles_num", len(info["obstacles"])))
            rows = self._rows(info["obstacles"], n)
            ttc.append(obstacle_time_to_collision(info["position"], info["velocity"], rows,
                                                  float(info.get("drone_radius", 0.0)), self.half_height))
        self._ttc = torch.tensor(ttc, dtype=torch.float64)

    def _rows(self, obstacles: Any, n: int) -> Any:
        o = np.asarray(obstacles, dtype=np.float64)[:n]
        if o.ndim != 2 or o.shape[1] <= self.extent_column:
            raise ValueError(f"obstacles must have more than {self.extent_column} columns. Got shape {o.shape}.")
        return np.concatenate([o[:, :2], o[:, self.extent_column:self.extent_column + 1]], axis=1)

    image = False

    def intervene(self, observation: torch.Tensor, state: torch.Tensor | None,
                  carry: dict[str, torch.Tensor] | None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Advance one control step on the TTC of the last :meth:`observe`.

        Args:
            observation: ``(B, ...)``: gives the batch size, dtype and device only.
            state: ignored (checked).
            carry: the last step's carry (``CARRY_SPEC``), None: every flight starts.

        Returns:
            ``(I, carry)``: ``I`` ``(B,)`` in {0, 1}.
        """
        B = self._check_inputs(observation, state)
        if self._ttc is None or self._ttc.shape[0] != B:
            got = None if self._ttc is None else self._ttc.shape[0]
            raise RuntimeError(f"call observe(infos) with {B} infos before step(). Got {got}.")
        dtype = observation.dtype if observation.is_floating_point() else torch.float32
        ttc = self._ttc.to(device=observation.device, dtype=dtype)
        on, carry = self._decide(ttc, carry)
        return on.to(dtype), carry


# ----------------------------------------------------------------------------- random


class RandomGate(_BatchedGate):
    """Interventions at random: a two-state Markov chain per batch entry.

    Each step an entry flying as pilot (``I = 0``) hands over with probability ``p_on``;
    one under the guardian (``I = 1``) gives back with probability ``p_off``. Spells of
    intervention are then geometric with mean ``1 / p_off`` steps, and the stationary
    share of intervention is ``p_on / (p_on + p_off)``. Solving for the two targets::

        p_off = dt / mean_duration_s
        p_on  = rate * p_off / (1 - rate)

    Both must be probabilities, hence ``mean_duration_s >= dt`` and
    ``rate <= mean_duration_s / (mean_duration_s + dt)`` (the pilot's spells last at least
    a step). Entries start (and ``reset`` puts them) at ``I = 0``; the random stream is a
    seeded CPU ``torch.Generator`` that ``reset`` leaves alone, so a run is reproducible
    from ``seed`` and the number of steps.

    Args:
        rate: long-run share of steps with ``I = 1``, in [0, 1).
        mean_duration_s: mean length of an intervention (s).
        dt: control period (s).
        seed: seed of the generator, or one seed per batch entry (a list): each entry then
            draws from its own stream.

    Examples:
        >>> import torch
        >>> gate = RandomGate(rate=0.2, mean_duration_s=1.0, dt=0.05, seed=0)
        >>> gate.step(torch.zeros(4, 3, 19, 33)).shape
        torch.Size([4])
    """

    def __init__(self, rate: float, mean_duration_s: float, dt: float = 0.05,
                 seed: int = 0) -> None:
        super().__init__()
        self.rate = check_range("rate", rate, 0.0)
        if not self.rate < 1.0:
            raise ValueError(f"rate must be in [0, 1) (at rate 1 the pilot never flies). "
                             f"Got {rate}.")
        self.mean_duration_s = _check_positive("mean_duration_s", mean_duration_s)
        self.dt = _check_positive("dt", dt)
        if self.mean_duration_s < self.dt:
            raise ValueError(f"mean_duration_s must be >= dt = {self.dt} (an intervention "
                             f"lasts at least one step). Got {mean_duration_s}.")
        self.p_off = self.dt / self.mean_duration_s
        self.p_on = self.rate * self.p_off / (1.0 - self.rate)
        if self.p_on > 1.0 + 1e-12:
            limit = self.mean_duration_s / (self.mean_duration_s + self.dt)
            raise ValueError(f"rate must be at most mean_duration_s / (mean_duration_s + dt) "
                             f"= {limit:.6g} for mean_duration_s={self.mean_duration_s}, "
                             f"dt={self.dt} (the pilot's spells last at least one step). "
                             f"Got {rate}.")
        self.p_on = min(self.p_on, 1.0)
        seeds = list(seed) if isinstance(seed, list | tuple) else [seed]
        if not seeds or any(not isinstance(s, int) or isinstance(s, bool) for s in seeds):
            raise TypeError(f"seed must be an int or a non-empty list of ints. Got {seed!r}.")
        self.seed = seed
        self.generator = torch.Generator().manual_seed(seeds[0])
        # one stream per batch entry: an entry's draws then do not depend on which other
        # entries share its batch (a run split into seed ranges draws what one run draws)
        self._generators = ([torch.Generator().manual_seed(s) for s in seeds]
                            if isinstance(seed, list | tuple) else None)

    CARRY_SPEC = {"on": torch.bool}
    """``"on"``: the guardian flies (the chain's state; the random stream is the gate's)."""
    image = False

    def intervene(self, observation: torch.Tensor, state: torch.Tensor | None,
                  carry: dict[str, torch.Tensor] | None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Advance one control step; ``observation`` gives only the batch size, dtype and
        device (any tensor with the batch first), ``state`` is checked and ignored.

        The draws come from the gate's generators, which every call advances: the carry
        holds the chain's state, not the stream's.

        Returns:
            ``(I, carry)``: ``I`` ``(B,)`` in {0, 1}.
        """
        B = self._check_inputs(observation, state)
        # the chain runs on CPU beside its generators
        on = self._start(carry, B, observation.device)["on"].cpu()
        if self._generators is None:
            u = torch.rand(B, generator=self.generator, dtype=torch.float64)
        elif len(self._generators) != B:
            raise ValueError(f"observation must have batch size {len(self._generators)} (one per seed). Got {B}.")
        else:
            u = torch.cat([torch.rand(1, generator=g, dtype=torch.float64) for g in self._generators])
        on = torch.where(on, u >= self.p_off, u < self.p_on)
        dtype = observation.dtype if observation.is_floating_point() else torch.float32
        return on.to(device=observation.device, dtype=dtype), {"on": on.to(observation.device)}


# --------------------------------------------------------------------------- constant


class ConstantGate(_BatchedGate):
    """A fixed ``I`` every step: the cooperative QP as a fixed-weight linear blend.

    ``value`` may exceed 1: in the QP ``I`` multiplies ``Q_G``, and blends that favour the
    guardian (``alpha > Q_G / (Q_h + Q_G)``) need ``I > 1``; see
    :func:`blend_to_intervention`.

    Args:
        value: ``I``, finite and >= 0.
    """

    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = _check_nonnegative("value", value)

    image = False

    def intervene(self, observation: torch.Tensor, state: torch.Tensor | None,
                  carry: dict[str, torch.Tensor] | None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``(B,)`` filled with ``value`` (``observation`` gives batch size, dtype, device);
        the carry is empty."""
        B = self._check_inputs(observation, state)
        self._start(carry, B, observation.device)
        dtype = observation.dtype if observation.is_floating_point() else torch.float32
        return torch.full((B,), self.value, dtype=dtype, device=observation.device), {}


def blend_to_intervention(alpha: float, guardian_weight: float, pilot_weight: float = 1.0
                          ) -> float:
    """The ``I`` at which the cooperative QP is the blend ``(1 - alpha) u_R + alpha u_G``.

    Without active constraints and with scalar weights the QP answers
    ``u = (Q_h u_R + I Q_G u_G) / (Q_h + I Q_G)``; equating the weight of ``u_G`` with
    ``alpha`` gives ``I = alpha Q_h / ((1 - alpha) Q_G)``.

    Args:
        alpha: weight of the guardian's control in the blend, in [0, 1) (``alpha = 1``
            would need ``I = inf``).
        guardian_weight: ``Q_G`` (> 0).
        pilot_weight: ``Q_h`` (> 0).

    Returns:
        ``I >= 0``.
    """
    a = check_range("alpha", alpha, 0.0)
    if not a < 1.0:
        raise ValueError(f"alpha must be in [0, 1) (alpha = 1 needs an infinite I). Got {alpha}.")
    q_g = _check_positive("guardian_weight", guardian_weight)
    q_h = _check_positive("pilot_weight", pilot_weight)
    return a * q_h / ((1.0 - a) * q_g)
