"""A trained network as the pilot: any guardian-style TensorDict module can fly.

Used to fly the pilot-imitation network ``f_R`` alone, or any ``GuardianPolicy`` as a
pilot. The module is duck-typed (this layer does not import the policies): it must read
``"observation"`` (and ``"recurrent_state"``, ``"is_init"``, and ``"state"``, the env's
state vector, when the env observation has one) and write ``"action"`` and
``("next", "recurrent_state")``; if it writes ``"attention_center"`` that center serves as
the pilot's gaze.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from guardian_policy.pilots.base import GazeSample, Pilot, sanitize_gaze


class NetworkPilot(Pilot):
    """Fly ``module`` on ``observation[observation_key]`` with its own recurrent state.

    Args:
        module: the network (e.g. ``GuardianPolicy.from_pretrained("canyon_pilot")``).
        observation_key: the image entry of the env's Dict observation; None: its one entry
            shaped (C, H, W), found at the first step (an error names the entries when there
            are several or none).
        dt: control period (s), for the gaze clock.
    """

    def __init__(self, module: Any, observation_key: str | None = None, dt: float = 0.05) -> None:
        if not callable(module):
            raise TypeError(f"module must be a callable TensorDict module. Got {type(module).__name__}.")
        self.module, self.key, self.dt = module, observation_key, float(dt)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._state: torch.Tensor | None = None
        self._first = True
        self._t = 0.0
        self._center = (math.nan, math.nan)

    @torch.no_grad()
    def act(self, observation: Any, info: dict) -> np.ndarray:
        if isinstance(observation, dict) and self.key is None:
            images = [k for k, v in observation.items() if np.ndim(v) == 3]
            if len(images) != 1:
                raise ValueError(f"observation_key must name the image entry: the observation has "
                                 f"{len(images)} entries shaped (C, H, W) {images} among {sorted(observation)}.")
            self.key = images[0]
        image = observation[self.key] if isinstance(observation, dict) else observation
        td = TensorDict({"observation": torch.as_tensor(np.asarray(image), dtype=torch.float32)[None],
                         "is_init": torch.tensor([[self._first]])}, [1])
        if isinstance(observation, dict) and "state" in observation:  # for policies that read instruments
            td["state"] = torch.as_tensor(np.asarray(observation["state"]), dtype=torch.float32)[None]
        if self._state is not None:
            td["recurrent_state"] = self._state
        self.module(td)
        self._state = td["next", "recurrent_state"]
        self._first = False
        center = td.get("attention_center", None)
        self._center = tuple(center[0].tolist()) if center is not None else (math.nan, math.nan)
        self._t += self.dt
        return td["action"][0].numpy().astype(np.float32)

    def gaze(self, t: float) -> GazeSample:
        return sanitize_gaze(t, *self._center)
