"""Identify the quadrotor prediction model of the cooperative QP from ForestTarget (RotorPy).

``python -m guardian_policy.sysid.quadrotor [--episodes 12] [--out PATH]``

Procedure (the one :mod:`~guardian_policy.coop.linear_models` describes):

1. fly ForestTarget-v0 (Hummingbird, 10 Hz control, the velocity flight controller of
   :mod:`~guardian_policy.envs.forest.drone`) with random piecewise-constant commands in
   the env's action space: each of the 4 channels (forward, right, up, yaw rate; [-1, 1])
   independently drawn uniform, zero with probability 0.2, held for 0.3-1.5 s; the vertical
   one redrawn towards the middle as soon as the drone leaves 1-4.5 m of height (so that
   flights end on trees, not on the ground or the 6 m ceiling). A flight ends at a crash
   (that last, cut step is dropped) or after ``max_time`` seconds;
2. log the world position, velocity and yaw and the applied action at every control step;
3. express the flights the way the QP sees them: in the *frame frozen at the start of the
   horizon* (the heading frame of the step it solves at: level, turned by the yaw then,
   position offsets from the position then), every window of ``horizon`` steps (1 s) in
   the frame of its first step. The state (:data:`STATE_NAMES`) is

   | index | state | unit |
   |---|---|---|
   | 0 | forward offset (along the frozen heading) | m |
   | 1 | right offset | m |
   | 2 | height above the ground | m |
   | 3 | forward velocity (frozen heading frame) | m/s |
   | 4 | right velocity | m/s |
   | 5 | up velocity | m/s |
   | 6 | yaw offset from the frozen heading, turning right positive | rad |
   | 7 | roll (right side down positive) | rad |
   | 8 | pitch (nose up positive) | rad |

   Roll and pitch carry the acceleration the velocity loop has already tilted to: without
   them (7 states) the held-out one-step R^2 of the forward / right velocity is 0.990 /
   0.977 and the 1 s RMSE of the forward / right offset 0.11 / 0.09 m, with them 0.998 /
   0.987 and 0.06 / 0.07 m. At a QP step,
   :func:`quadrotor_state` gives ``x0 = (0, 0, height, v_forward, v_right, v_up, 0,
   roll, pitch)``, all read off the env's ``observation["state"]``;
4. least squares for ``[A B]`` on every transition of every window (one starting at
   every step) of the identification flights (seeds 30,000 and up, used by nothing else)
   with :func:`~guardian_policy.coop.linear_models.fit_linear_model`, the offsets, the
   height and the yaw offset as ``integrators`` (:data:`INTEGRATORS`: the flight does not
   depend on where the drone is or which way the frozen frame points, so their columns of
   ``A`` stay the identity's and the model has exactly four unit eigenvalues, the rest
   inside the unit circle; a free fit finds spurious couplings, a yaw pole at 1.02);
   ``C`` picks
   ``y = (forward offset, right offset, height)``, the outputs the forest's safety set
   bounds (trees as half-planes or boxes in the frozen heading frame, ground and ceiling);
5. validate on held-out flights: one-step R^2 per state and the RMSE of open-loop
   predictions over the horizon (10 steps, 1 s), written next to the matrices; tighten the
   QP's output bounds by that error.

Shipped model (12 flights of at most 30 s, 2,385 steps; 4 held-out flights, 92 windows of 1 s):

| state | forward | right | height | v_fwd | v_right | v_up | yaw | roll | pitch |
|---|---|---|---|---|---|---|---|---|---|
| one-step R^2 | 1.000 | 1.000 | 1.000 | 0.998 | 0.987 | 0.986 | 0.994 | 0.832 | 0.953 |
| RMSE over 1 s | 0.062 m | 0.065 m | 0.051 m | 0.16 m/s | 0.20 m/s | 0.12 m/s | 0.055 rad | 0.048 rad | 0.057 rad |

The commands are velocities in the heading frame *of the moment*, which turns with the
yaw, while the model keeps the frame frozen: the linear model ignores that rotation, and
the 1 s RMSE includes what it costs at the yaw rates flown (up to 60 deg/s).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch

from guardian_policy.coop.linear_models import MODELS_DIR, LinearModel, fit_linear_model
from guardian_policy.envs.forest.spec import FOREST_TARGET_ID
from guardian_policy.pilots.flight import Transition
from guardian_policy.pilots.flight import fly as fly_commands
from guardian_policy.sysid import identification
from guardian_policy.utils.angles import wrap_angle

MODEL_PATH = MODELS_DIR / "quadrotor_hummingbird.json"
STATE_NAMES = ("forward_m", "right_m", "height_m", "v_forward_m_s", "v_right_m_s", "v_up_m_s",
               "yaw_right_rad", "roll_rad", "pitch_rad")
INPUT_NAMES = ("forward_velocity", "right_velocity", "up_velocity", "yaw_rate")
OUTPUT_NAMES = ("forward_m", "right_m", "height_m")
OUTPUTS = [0, 1, 2]  # rows of the state that C picks
INTEGRATORS = [0, 1, 2, 6]  # offsets, height, yaw offset: their columns of A are the identity's
FIRST_SEED = 30_000
HORIZON = 10  # steps of the windows (1 s at 10 Hz)
HEIGHT_BAND = (1.0, 4.5)  # m: the vertical command turns back outside it


def quadrotor_state(observation: dict) -> np.ndarray:
    """The QP's ``x0`` ``(9,)`` from a ForestTarget observation (the frame frozen now)."""
    s = np.asarray(observation["state"], dtype=np.float64)
    return np.array([0.0, 0.0, s[2], s[3], s[4], s[5], 0.0, s[6], s[7]])


class _RandomCommands:
    """Random piecewise-constant commands (step 1 of the procedure), drawn from the
    flight's seed; ``inputs`` keeps the applied float64 commands."""

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.hold = np.zeros(4, dtype=int)
        self.u = np.zeros(4)
        self.inputs: list[np.ndarray] = []

    def act(self, observation: dict, info: dict) -> np.ndarray:
        rng, u, hold = self.rng, self.u, self.hold
        for i in np.flatnonzero(hold <= 0):
            u[i] = 0.0 if rng.random() < 0.2 else rng.uniform(-1.0, 1.0)
            hold[i] = rng.integers(3, 16)
        z = info["position"][2]
        lo, hi = HEIGHT_BAND
        if (z < lo and u[2] <= 0.0) or (z > hi and u[2] >= 0.0):
            u[2] = (1.0 if z < lo else -1.0) * rng.uniform(0.2, 1.0)
            hold[2] = rng.integers(3, 16)
        hold -= 1
        self.inputs.append(u.copy())
        return u.astype(np.float32)


def fly(env, seed: int, max_time: float = 30.0) -> dict[str, np.ndarray]:
    """One flight of ForestTarget ``env`` under random piecewise-constant commands.

    Returns:
        ``position`` ``(T + 1, 3)``, ``velocity`` ``(T + 1, 3)``, ``attitude``
        ``(T + 1, 3)`` (roll, pitch, yaw) and ``action`` ``(T, 4)``; a crash's last step
        is not in it.
    """
    commands = _RandomCommands()
    log: dict[str, list] = {"position": [], "velocity": [], "attitude": []}

    def keep(t: Transition) -> None:
        if t.step == 0:
            for key in log:
                log[key].append(t.info[key])
        if not t.next_info["crash"]:
            for key in log:
                log[key].append(t.next_info[key])

    fly_commands(commands, env, seed, max_steps=int(round(max_time / env.unwrapped.dt)), on_step=keep)
    log["action"] = commands.inputs[:len(log["position"]) - 1]
    return {k: np.array(v, dtype=np.float64) for k, v in log.items()}


def frozen_frame_states(flight: dict[str, np.ndarray], start: int, steps: int) -> np.ndarray:
    """States ``(steps + 1, 9)`` of ``flight`` from step ``start``, in its frame then."""
    p = flight["position"][start:start + steps + 1]
    v = flight["velocity"][start:start + steps + 1]
    att = flight["attitude"][start:start + steps + 1]
    yaw0 = att[0, 2]
    cy, sy = math.cos(yaw0), math.sin(yaw0)
    d = p[:, :2] - p[0, :2]
    dyaw = wrap_angle(att[:, 2] - yaw0)
    return np.stack([cy * d[:, 0] + sy * d[:, 1], sy * d[:, 0] - cy * d[:, 1], p[:, 2],
                     cy * v[:, 0] + sy * v[:, 1], sy * v[:, 0] - cy * v[:, 1], v[:, 2],
                     -dyaw, att[:, 0], att[:, 1]], axis=1)


def windows(flights: list[dict], horizon: int = HORIZON, stride: int = HORIZON
            ) -> list[identification.Episode]:
    """``(x (horizon + 1, 9), u (horizon, 4))`` every ``stride`` steps, each in its frame."""
    out = []
    for f in flights:
        for k in range(0, len(f["action"]) - horizon + 1, stride):
            out.append((frozen_frame_states(f, k, horizon), f["action"][k:k + horizon]))
    return out


def log_flights(seeds: list[int], max_time: float = 30.0, env_kwargs: dict | None = None
                ) -> dict:
    """Fly ``seeds`` (one flight each); ``{"flights": [...], "dt": control period}``."""
    import guardian_policy.envs  # noqa: F401

    # the camera is not needed: the smallest image keeps the flights cheap
    env = gym.make(FOREST_TARGET_ID, **{"resolution": (2, 2), **(env_kwargs or {})})
    flights = [fly(env, seed, max_time) for seed in seeds]
    dt = float(env.unwrapped.dt)
    env.close()
    return {"flights": flights, "dt": dt}


def validate(model: LinearModel, flights: list[dict], horizon: int = HORIZON) -> dict:
    """One-step R^2 per state and open-loop RMSE over ``horizon`` steps, per state.

    Both on the windows of ``flights`` starting every ``horizon`` steps.
    """
    w = windows(flights, horizon, horizon)
    return identification.validate(model, w, STATE_NAMES, horizon, windows=w)


def identify(episodes: int = 12, validation_episodes: int = 4, max_time: float = 30.0) -> dict:
    """Fit on ``episodes`` seeds from 30,000, validate on the next ``validation_episodes``."""
    fit_seeds, val_seeds = identification.fit_and_validation_seeds(FIRST_SEED, episodes,
                                                                   validation_episodes)
    log = log_flights(fit_seeds, max_time)
    w = windows(log["flights"], HORIZON, stride=1)  # every step starts a window
    x = torch.as_tensor(np.concatenate([wx[:-1] for wx, _ in w]))
    x_next = torch.as_tensor(np.concatenate([wx[1:] for wx, _ in w]))
    u = torch.as_tensor(np.concatenate([wu for _, wu in w]))
    model = fit_linear_model(x, u, x_next, x[:, OUTPUTS], log["dt"], integrators=INTEGRATORS)
    held_out = log_flights(val_seeds, max_time)
    return identification.model_record(
        model, STATE_NAMES, INPUT_NAMES, OUTPUT_NAMES,
        fit_seeds=fit_seeds, validation_seeds=val_seeds,
        steps=int(sum(len(f["action"]) for f in log["flights"])), samples=int(len(x)),
        integrators=INTEGRATORS, horizon=HORIZON, max_time=max_time, validation=validate(model, held_out["flights"]),
        command=(f"python -m guardian_policy.sysid.quadrotor --episodes {episodes} "
                 f"--validation-episodes {validation_episodes}"))


def main(argv: list[str] | None = None) -> dict:
    return identification.main(argv, __doc__.split("\n")[0], identify, MODEL_PATH, 12, 4, [
        ("--max-time", float, 30.0, "longest flight (s)")])


if __name__ == "__main__":
    main()
