"""Closed-loop augmentation: push the aircraft off the pilot's path, record how it recovers.

A policy cloned only from clean expert flight never sees the states it drifts into by its
own errors (covariate shift). The paper fixed that for the drone by starting the expert
from perturbed states; we do it inside the recorded flight, two ways:

- ``mode="action"`` (any env): now and then, for ``min_steps..max_steps`` steps, the
  action sent to the env is replaced by a held random stick deflection (uniform in
  ``[-magnitude, magnitude]`` per axis, or ``[-axis_magnitude[i], axis_magnitude[i]]``
  on axis ``i``: a drone's forward, lateral, vertical and yaw commands need different
  sizes) instead of the pilot's. The pilot is still asked
  for its action at every frame and that is the recorded label (``action``), so the
  dataset holds the pilot's corrective action on states off its own path (DAgger-style
  relabelling). ``complementary_info.applied_action`` holds what really flew, ``perturbed`` flags the frames.
- ``mode="policy"`` (DAgger, Ross et al. 2011): a learned policy (``policy``, a saved
  ``GuardianPolicy`` folder) runs at every frame and flies the bursts, while the pilot
  (the expert) labels every frame. The dataset then holds the expert's answer on the
  states the learner drifts into by its own errors, the ones plain cloning never sees.
- ``mode="state"`` (envs with a hook): at the start of a burst the recorder calls
  ``env.unwrapped.perturb(rng, position_m=..., heading_rad=..., attitude_rad=...)``,
  which must displace the aircraft by random offsets of up to those sizes; the pilot then
  flies from there (label = applied action). Fails with a clear message if the env lacks
  the hook.

Frames of a burst stay in the dataset; a trainer that wants clean flight only can drop
``perturbed`` frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guardian_policy.envs.canyon.spec import IMAGE_KEY as CANYON_IMAGE_KEY
from guardian_policy.pilots import NetworkPilot
from guardian_policy.policies import GuardianPolicy

AUGMENT_MODES = ("action", "policy", "state")


@dataclass
class AugmentConfig:
    """When and how recordings are perturbed (off by default)."""

    enabled: bool = False
    """Turn the augmentation on."""
    mode: str = "action"
    """``"action"``: replace the applied action for a few steps (any env); ``"state"``: call
    the env's ``perturb`` hook."""
    start_probability: float = 0.01
    """Chance per step that a burst starts (0.01 at 20 Hz: one every ~5 s)."""
    warmup_steps: int = 20
    """No burst during the first steps of an episode."""
    min_steps: int = 4
    """Shortest burst (steps)."""
    max_steps: int = 12
    """Longest burst (steps)."""
    magnitude: float = 0.7
    """``mode="action"``: largest stick deflection per axis, in action units."""
    axis_magnitude: list[float] | None = None
    """``mode="action"``: largest deflection of each action axis (A,), replacing
    ``magnitude``; null: ``magnitude`` on every axis."""
    position_m: float = 15.0
    """``mode="state"``: largest position offset (m)."""
    heading_deg: float = 10.0
    """``mode="state"``: largest heading offset (deg)."""
    attitude_deg: float = 10.0
    """``mode="state"``: largest roll / pitch offset (deg)."""
    policy: str | None = None
    """``mode="policy"``: the learner that flies the bursts (a saved-policy folder or shipped name)."""

    def __post_init__(self) -> None:
        if self.mode not in AUGMENT_MODES:
            raise ValueError(f"augment.mode must be one of {AUGMENT_MODES}. Got {self.mode!r}.")
        if not 0.0 <= self.start_probability <= 1.0:
            raise ValueError(
                f"augment.start_probability must be in [0, 1]. Got {self.start_probability}."
            )
        if not (1 <= self.min_steps <= self.max_steps):
            raise ValueError(
                "augment.min_steps and augment.max_steps must satisfy 1 <= min_steps <= max_steps. "
                f"Got {self.min_steps} and {self.max_steps}."
            )
        if self.warmup_steps < 0:
            raise ValueError(f"augment.warmup_steps must be >= 0. Got {self.warmup_steps}.")
        if self.mode == "policy" and not self.policy:
            raise ValueError("augment.mode='policy' needs augment.policy (a saved-policy folder).")
        for name in ("magnitude", "position_m", "heading_deg", "attitude_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"augment.{name} must be a non-negative number. Got {v}.")
        if self.axis_magnitude is not None and not all(
            isinstance(v, int | float) and math.isfinite(v) and v >= 0 for v in self.axis_magnitude
        ):
            raise ValueError(
                "augment.axis_magnitude must be null or a list of non-negative numbers (one per "
                f"action axis). Got {self.axis_magnitude!r}."
            )


class Perturber:
    """Decides, step by step, whether the applied action is the pilot's or a perturbation.

    Args:
        config: the augmentation settings.
        action_low, action_high: (A,) bounds of the action space.
        env: the env (``mode="state"`` calls ``env.unwrapped.perturb``).
        image_key: the image entry of the observation (``mode="policy"``: what the learner sees).
    """

    def __init__(
        self,
        config: AugmentConfig,
        action_low: np.ndarray,
        action_high: np.ndarray,
        env: object | None = None,
        image_key: str = CANYON_IMAGE_KEY,
    ) -> None:
        self.config = config
        self.low = np.asarray(action_low, dtype=np.float32)
        self.high = np.asarray(action_high, dtype=np.float32)
        if config.axis_magnitude is None:
            self.magnitude = np.full(self.low.shape, config.magnitude, dtype=np.float64)
        elif len(config.axis_magnitude) == self.low.size:
            self.magnitude = np.asarray(config.axis_magnitude, dtype=np.float64)
        else:
            raise ValueError(
                f"augment.axis_magnitude must have {self.low.size} entries (the action size). "
                f"Got {config.axis_magnitude!r}."
            )
        self._hook = None
        if config.enabled and config.mode == "state":
            core = getattr(env, "unwrapped", env)
            self._hook = getattr(core, "perturb", None)
            if not callable(self._hook):
                raise ValueError(
                    "augment.mode='state' needs an env with a perturb(rng, position_m, "
                    f"heading_rad, attitude_rad) method; {type(core).__name__} "
                    "has none. Use augment.mode='action' instead."
                )
        self.rng = np.random.default_rng(0)
        self._left = 0
        self._held: np.ndarray | None = None
        self._learner = None
        if config.enabled and config.mode == "policy":
            net = GuardianPolicy.from_pretrained(config.policy, write_saliency=False).eval()
            self._learner = NetworkPilot(net, observation_key=image_key,
                                         dt=float(getattr(getattr(env, "unwrapped", env), "dt", 0.05)))

    def reset(self, seed: int) -> None:
        """Restart for an episode; the bursts are a function of ``seed`` (reproducible)."""
        # Offset the stream so the perturbations are not correlated with the env's own
        # use of the same seed.
        self.rng = np.random.default_rng([int(seed), 0x5EED])
        self._left = 0
        self._held = None
        if self._learner is not None:
            self._learner.reset(seed)

    def __call__(self, step: int, label: np.ndarray, obs: object = None,
                 info: dict | None = None) -> tuple[np.ndarray, bool]:
        """The action to apply at ``step`` given the pilot's ``label`` (A,), and whether it
        is perturbed. ``mode="policy"`` needs the observation and info the pilot saw."""
        cfg = self.config
        if not cfg.enabled:
            return label, False
        learned = None
        if self._learner is not None:
            if obs is None:
                raise ValueError("augment.mode='policy' needs the observation at every step.")
            # the learner steps every frame so its recurrent state follows the flight
            learned = np.clip(self._learner.act(obs, info or {}), self.low, self.high).astype(np.float32)
        if (
            self._left == 0
            and step >= cfg.warmup_steps
            and self.rng.random() < cfg.start_probability
        ):
            self._left = int(self.rng.integers(cfg.min_steps, cfg.max_steps + 1))
            if cfg.mode == "policy":
                pass
            elif cfg.mode == "action":
                m = self.magnitude
                held = self.rng.uniform(-m, m)
                self._held = np.clip(held, self.low, self.high).astype(np.float32)
            else:
                self._hook(
                    self.rng,
                    position_m=cfg.position_m,
                    heading_rad=math.radians(cfg.heading_deg),
                    attitude_rad=math.radians(cfg.attitude_deg),
                )
        if self._left == 0:
            return label, False
        self._left -= 1
        if cfg.mode == "action":
            return self._held, True
        if cfg.mode == "policy":
            return learned, True
        return label, True
