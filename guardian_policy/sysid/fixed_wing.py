"""Identify the fixed-wing prediction model of the cooperative QP from CanyonRun (JSBSim).

``python -m guardian_policy.sysid.fixed_wing [--episodes 6] [--out PATH]``

Procedure (the one :mod:`~guardian_policy.coop.linear_models` describes):

1. fly CanyonRun (F-16, 20 Hz) with the scripted expert plus a persistently exciting input:
   a random binary sequence of +-``excitation`` on each stick channel, held for 0.25-0.75 s;
2. log ``x_k = (bank, roll rate, height above floor, climb rate)`` (rad, rad/s, m, m/s),
   the applied stick ``u_k = (roll, pitch)`` and ``x_{k+1}``; outputs ``y = (bank, height)``;
3. least squares for ``[A B]`` and ``C`` on the identification seeds (20,000 and up, used by
   nothing else) with :func:`~guardian_policy.coop.linear_models.fit_linear_model`;
4. validate on held-out seeds: one-step R^2 per state and the RMSE of open-loop predictions
   over the QP horizon (10 steps), written next to the matrices; tighten the QP's output
   bounds by that error.

The pitch stick commands load factor above the one that holds the flight path, so zero
stick holds the climb rate and the model needs no constant term.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from guardian_policy.coop.linear_models import MODELS_DIR, LinearModel, fit_linear_model
from guardian_policy.envs.canyon.spec import CANYON_RUN_ID
from guardian_policy.pilots import make_expert
from guardian_policy.pilots.flight import Transition, fly
from guardian_policy.sysid import identification

MODEL_PATH = MODELS_DIR / "fixed_wing_f16.json"
STATE_NAMES = ("bank_rad", "roll_rate_rad_s", "height_m", "climb_rate_m_s")
OUTPUT_NAMES = ("bank_rad", "height_m")
FIRST_SEED = 20_000


def fixed_wing_state(observation: dict, info: dict) -> np.ndarray:
    """The model's state ``(4,)`` from a CanyonRun step (also the QP's ``x0``)."""
    return np.array([info["attitude"][0], observation["state"][7], info["canyon_frame"][2],
                     info["velocity"][2]], dtype=np.float64)


class _ExcitedExpert:
    """The expert plus a random binary sequence of +-``excitation`` on each stick, held for
    5-15 steps, drawn from the flight's seed; ``inputs`` keeps the applied float64 sticks."""

    def __init__(self, expert, excitation: float) -> None:
        self.expert, self.excitation = expert, excitation
        self.inputs: list[np.ndarray] = []

    def reset(self, seed: int) -> None:
        self.expert.reset(seed)
        self.rng = np.random.default_rng(seed)
        self.hold, self.offset = 0, np.zeros(2)
        self.inputs = []

    def act(self, observation: dict, info: dict) -> np.ndarray:
        if self.hold <= 0:
            self.offset = self.excitation * self.rng.choice([-1.0, 1.0], 2)
            self.hold = int(self.rng.integers(5, 16))
        self.hold -= 1
        u = np.clip(np.asarray(self.expert.act(observation, info), dtype=np.float64) + self.offset, -1.0, 1.0)
        self.inputs.append(u)
        return u.astype(np.float32)


def _flight_states(pilot: _ExcitedExpert, env: gym.Env, seed: int) -> np.ndarray:
    """The model's states ``(T + 1, 4)`` along one excited flight from world ``seed``."""
    states: list[np.ndarray] = []

    def log(t: Transition) -> None:
        if t.step == 0:
            states.append(fixed_wing_state(t.observation, t.info))
        states.append(fixed_wing_state(t.next_observation, t.next_info))

    fly(pilot, env, seed, on_step=log)
    return np.array(states)


def log_transitions(seeds: list[int], excitation: float = 0.25, env_kwargs: dict | None = None
                    ) -> dict[str, np.ndarray]:
    """Fly and log ``x``, ``u``, ``x_next`` (N, .) and whole episodes for horizon checks."""
    env = gym.make(CANYON_RUN_ID, **{"obstacles": False, **(env_kwargs or {})})
    pilot = _ExcitedExpert(make_expert(env), excitation)
    xs, us, xn, episodes = [], [], [], []
    for seed in seeds:
        ep_x = _flight_states(pilot, env, seed)
        ep_u = np.array(pilot.inputs)
        xs.append(ep_x[:-1])
        us.append(ep_u)
        xn.append(ep_x[1:])
        episodes.append((ep_x, ep_u))
    env.close()
    return {"x": np.concatenate(xs), "u": np.concatenate(us), "x_next": np.concatenate(xn),
            "episodes": episodes, "dt": float(env.unwrapped.dt)}


def validate(model: LinearModel, episodes: list, horizon: int = 10) -> dict:
    """One-step R^2 per state and open-loop RMSE over ``horizon`` steps, per state."""
    return identification.validate(model, episodes, STATE_NAMES, horizon)


def identify(episodes: int = 6, validation_episodes: int = 2, excitation: float = 0.25) -> dict:
    """Fit on ``episodes`` seeds from 20,000, validate on the next ``validation_episodes``."""
    fit_seeds, val_seeds = identification.fit_and_validation_seeds(FIRST_SEED, episodes,
                                                                   validation_episodes)
    log = log_transitions(fit_seeds, excitation)
    x = torch.as_tensor(log["x"])
    y = x[:, [0, 2]]
    model = fit_linear_model(x, torch.as_tensor(log["u"]), torch.as_tensor(log["x_next"]), y, log["dt"])
    held_out = log_transitions(val_seeds, excitation)
    return identification.model_record(
        model, STATE_NAMES, ["roll_stick", "pitch_stick"], OUTPUT_NAMES,
        fit_seeds=fit_seeds, validation_seeds=val_seeds, samples=int(len(x)),
        excitation=excitation, validation=validate(model, held_out["episodes"]),
        command=f"python -m guardian_policy.sysid.fixed_wing --episodes {episodes}")


def main(argv: list[str] | None = None) -> dict:
    return identification.main(argv, __doc__.split("\n")[0], identify, MODEL_PATH, 6, 2, [
        ("--excitation", float, 0.25, "stick excitation")])


if __name__ == "__main__":
    main()
