"""SharedAutonomyWrapper: put the guardian between a pilot and any gymnasium environment.

The wrapped env's action is the pilot's command ``u_R``; the env underneath receives the
applied control ``u`` of :class:`SharedAutonomyPolicy`. Pass ``action=None`` to ``step``
to let the wrapper ask its ``pilot`` (``pilot.act(observation, info)``). The pilot's gaze
(``pilot.gaze(t)``) is the attention source unless a pilot-imitation network ``f_R`` is
given.

Time: the wrapper's clock ``t`` is simulated, ``k * dt`` at step ``k`` after ``reset``.
``pilot.gaze(t)`` returns a sample whose ``t`` is on that clock; its age, ``t - sample.t``,
goes to the switch, which hands over to the guardian when it exceeds ``max_stale_s``. Live
sources stamp samples on their own clock and convert by measuring the age there
(:mod:`guardian_policy.pilots.live_gaze`), so a tracker that stops streaming ages in real
time however fast the simulation runs.

Nothing the pilot returns crashes a step: a command that is None, not numeric (a string,
an object), of the wrong size, NaN/inf or outside the action bounds hands that step to the
guardian (``pilot_fallback``); a guardian whose action or saliency is NaN/inf hands it to
the pilot's command (``guardian_fallback``; both unusable: the neutral command), as
:class:`SharedAutonomyPolicy` documents. A gaze that is not a sample reads as unknown
attention.

``info`` gains ``"shared_autonomy"``:

=========================  =====================================================
``pilot_action``           (m,) float32, the command as received (NaN where it could
                           not be read as m numbers)
``pilot_fallback``         bool, the guardian flew because the command was unusable
``pilot_fallback_reason``  ``""`` or ``"missing"``, ``"type"``, ``"shape"``,
                           ``"not finite"``, ``"out of bounds"``
``guardian_fallback``      bool, the guardian was unusable: the pilot's command held
``guardian_action``        (m,) the guardian's proposal (NaN when it failed)
``applied_action``         (m,) what the env received, always finite
``intervention``           ``I`` in [0, 1]
``switch_reason``          the switch's :class:`~guardian_policy.coop.SwitchReason` name
``attention_distance``     ``||d_R - d_G||``, NaN when the pilot's attention is unknown
``attention_age``          seconds since the pilot's gaze sample was taken (0 with ``f_R``)
``guardian_center``,       (2,) attention centers
``pilot_center``
``qp_status``              dict of :class:`~guardian_policy.coop.QPStatus` fields
``saliency``               (H, W) the guardian's VisualBackProp map
=========================  =====================================================
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

from guardian_policy.coop.attention_sources import GazeAttention, SaliencyAttention
from guardian_policy.coop.qp_layer import CooperativeQP, default_qp
from guardian_policy.coop.shared_autonomy import SharedAutonomyPolicy
from guardian_policy.coop.switch import InterventionSwitch, SwitchConfig, SwitchReason
from guardian_policy.envs.spec import image_entry, made_env_id
from guardian_policy.keys import (
    CENTER_KEY,
    DISTANCE_KEY,
    FALLBACK_KEY,
    GUARDIAN_ACTION_KEY,
    GUARDIAN_FALLBACK_KEY,
    INTERVENTION_KEY,
    IS_INIT_KEY,
    PILOT_ACTION_KEY,
    PILOT_AGE_KEY,
    PILOT_CENTER_KEY,
    PILOT_GAZE_AGE_KEY,
    PILOT_GAZE_KEY,
    QP_STATE_KEY,
    QP_STATUS_KEY,
    REASON_KEY,
    SALIENCY_KEY,
)
from guardian_policy.policies.modeling_guardian import GuardianPolicy


class SharedAutonomyWrapper(gym.Wrapper):
    """Shared control of ``env`` by a pilot and the guardian.

    Args:
        env: a gymnasium env with a ``Dict`` observation holding the image the guardian sees.
        guardian: the guardian ``f_G``.
        pilot: who flies (a :class:`~guardian_policy.pilots.Pilot`); may be None when every
            ``step`` passes the pilot's command.

    Keyword Args:
        observation_key: the image entry of the observation (None: the one the env's
            :class:`~guardian_policy.envs.EnvSpec` names, else the Dict's one ``(C, H, W)``
            entry; see :func:`guardian_policy.envs.spec.image_entry`).
        f_R: a pilot-imitation network: its saliency replaces the pilot's gaze.
        switch: the switch config (default: ``d_f = 0.1``, ``dt`` of the env).
        qp: the cooperative QP (default :func:`default_qp`).
        qp_state: ``(observation, info) -> x0`` when the QP has a linear model.
    """

    def __init__(self, env: gym.Env, guardian: GuardianPolicy, pilot: Any = None, *,
                 observation_key: str | None = None, f_R: GuardianPolicy | None = None,
                 switch: SwitchConfig | None = None, qp: CooperativeQP | None = None,
                 qp_state: Any = None) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, gym.spaces.Dict):
            raise ValueError(f"env must have a Dict observation holding the guardian's image. "
                             f"Got {env.observation_space}.")
        observation_key = image_entry(env.observation_space, observation_key, made_env_id(env))
        dt = float(getattr(env.unwrapped, "dt", 1.0 / env.metadata.get("render_fps", 20)))
        self.dt = dt
        self.pilot = pilot
        self.observation_key = observation_key
        attention = GazeAttention() if f_R is None else SaliencyAttention(f_R)
        config = switch or SwitchConfig(d_f=0.1, dt=dt)
        self.policy = SharedAutonomyPolicy(guardian, attention, InterventionSwitch(config),
                                           qp or default_qp(env.action_space))
        self.qp_state = qp_state
        self._obs: Any = None
        self._info: dict = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.pilot is not None:
            self.pilot.reset(seed)
        self._td = TensorDict({IS_INIT_KEY: torch.ones(1, 1, dtype=torch.bool)}, [1])
        self._t = 0.0
        self._obs, self._info = obs, info
        return obs, info

    def _gaze(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The pilot's gaze now as ``(x, y, valid)`` (1, 3) and its age in seconds (1,)."""
        sample = self.pilot.gaze(self._t) if hasattr(self.pilot, "gaze") else None
        try:
            x, y, valid, t = float(sample.x), float(sample.y), bool(sample.valid), float(sample.t)
        except (AttributeError, TypeError, ValueError):
            return torch.tensor([[math.nan, math.nan, 0.0]]), torch.tensor([math.inf])
        # a sample that cannot say when it was taken cannot be trusted as current
        age = max(0.0, self._t - t) if math.isfinite(t) else math.inf
        return torch.tensor([[x, y, float(valid)]], dtype=torch.float32), torch.tensor([age])

    def _command(self, action: Any) -> tuple[np.ndarray, str]:
        """The pilot's command as (m,) float32 and why it is unusable (``""``: usable here;
        the policy still checks finiteness and bounds)."""
        m = int(self.env.action_space.shape[0])
        unusable = np.full(m, np.nan, dtype=np.float32)
        if action is None:
            return unusable, "missing"
        if isinstance(action, torch.Tensor):
            action = action.detach().cpu()
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):  # ragged sequences
            return unusable, "type"
        if a.dtype.kind not in "iuf":  # strings, objects, bools, complex numbers
            return unusable, "type"
        if a.size != m:
            return unusable, "shape"
        return a.astype(np.float32).reshape(m), ""

    def step(self, action: Any = None):
        """One control step: the pilot's command, the guardian, the switch and the QP.

        Args:
            action: the pilot's command ``u_R`` (m,); None asks ``pilot.act``.

        Returns:
            gymnasium's ``(observation, reward, terminated, truncated, info)`` of the env,
            which received the applied control; ``info["shared_autonomy"]`` as the module
            describes.
        """
        if action is None:
            if self.pilot is None:
                raise ValueError("action must be the pilot's command when the wrapper has no pilot. Got None.")
            action = self.pilot.act(self._obs, self._info)
        command, reason = self._command(action)
        td = self._td
        td.set(self.policy.guardian.config.observation_key,
               torch.as_tensor(np.asarray(self._obs[self.observation_key]), dtype=torch.float32)[None])
        if "state" in self._obs:  # the env's instruments, for policies that read them
            td.set("state", torch.as_tensor(np.asarray(self._obs["state"]), dtype=torch.float32)[None])
        if not reason:  # else left missing: the policy's fallback for an absent command
            td.set(PILOT_ACTION_KEY, torch.from_numpy(command.copy())[None])
        gaze, age = self._gaze()
        td.set(PILOT_GAZE_KEY, gaze)
        td.set(PILOT_GAZE_AGE_KEY, age)
        if self.qp_state is not None:
            td.set(QP_STATE_KEY, torch.as_tensor(self.qp_state(self._obs, self._info), dtype=torch.float32)[None])
        with torch.no_grad():
            self.policy(td)
        applied = td.get("action")[0].numpy().astype(self.env.action_space.dtype)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        fallback = bool(td.get(FALLBACK_KEY)[0])
        if fallback and not reason:
            reason = "not finite" if not np.isfinite(command).all() else "out of bounds"
        info = dict(info)
        age = td.get(PILOT_AGE_KEY, None)
        info["shared_autonomy"] = {
            "pilot_action": command,
            "pilot_fallback": fallback,
            "pilot_fallback_reason": reason,
            "guardian_fallback": bool(td.get(GUARDIAN_FALLBACK_KEY)[0]),
            "guardian_action": td.get(GUARDIAN_ACTION_KEY)[0].numpy(),
            "applied_action": applied,
            "intervention": float(td.get(INTERVENTION_KEY)[0]),
            "switch_reason": SwitchReason(int(td.get(REASON_KEY)[0])).name,
            "attention_distance": float(td.get(DISTANCE_KEY)[0]),
            "attention_age": 0.0 if age is None else float(age.reshape(-1)[0]),
            "guardian_center": td.get(CENTER_KEY)[0].numpy(),
            "pilot_center": td.get(PILOT_CENTER_KEY)[0].numpy(),
            "qp_status": {k: v[0].item() for k, v in td.get(QP_STATUS_KEY).items()},
            "saliency": td.get(SALIENCY_KEY)[0].numpy(),
        }
        self._td = self.policy.carry_over(td)
        self._t += self.dt
        self._obs, self._info = obs, info
        return obs, reward, terminated, truncated, info
