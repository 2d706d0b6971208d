"""Identify the fixed-wing prediction model of the cooperative QP from CanyonRun (JSBSim).

``python -m guardian_policy.coop.identify_fixed_wing [--episodes 6] [--out PATH]``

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

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from guardian_policy.coop.condensing import simulate
from guardian_policy.coop.linear_models import LinearModel, fit_linear_model

MODEL_PATH = Path(__file__).resolve().parent / "models" / "fixed_wing_f16.json"
STATE_NAMES = ("bank_rad", "roll_rate_rad_s", "height_m", "climb_rate_m_s")
OUTPUT_NAMES = ("bank_rad", "height_m")
FIRST_SEED = 20_000


def fixed_wing_state(observation: dict, info: dict) -> np.ndarray:
    """The model's state ``(4,)`` from a CanyonRun step (also the QP's ``x0``)."""
    return np.array([info["attitude"][0], observation["state"][7], info["canyon_frame"][2],
                     info["velocity"][2]], dtype=np.float64)


def log_transitions(seeds: list[int], excitation: float = 0.25, env_kwargs: dict | None = None
                    ) -> dict[str, np.ndarray]:
    """Fly and log ``x``, ``u``, ``x_next`` (N, .) and whole episodes for horizon checks."""
    import gymnasium as gym

    import guardian_policy.envs  # noqa: F401
    from guardian_policy.pilots import make_expert

    env = gym.make("guardian_policy/CanyonRun-v0", **{"obstacles": False, **(env_kwargs or {})})
    expert = make_expert(env)
    xs, us, xn, episodes = [], [], [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        obs, info = env.reset(seed=seed)
        expert.reset(seed)
        hold, offset = 0, np.zeros(2)
        ep_x, ep_u = [fixed_wing_state(obs, info)], []
        done = False
        while not done:
            if hold <= 0:
                offset = excitation * rng.choice([-1.0, 1.0], 2)
                hold = int(rng.integers(5, 16))
            hold -= 1
            u = np.clip(np.asarray(expert.act(obs, info), dtype=np.float64) + offset, -1.0, 1.0)
            obs, _, terminated, truncated, info = env.step(u.astype(np.float32))
            done = terminated or truncated
            ep_u.append(u)
            ep_x.append(fixed_wing_state(obs, info))
        ep_x = np.array(ep_x)
        ep_u = np.array(ep_u)
        xs.append(ep_x[:-1])
        us.append(ep_u)
        xn.append(ep_x[1:])
        episodes.append((ep_x, ep_u))
    env.close()
    return {"x": np.concatenate(xs), "u": np.concatenate(us), "x_next": np.concatenate(xn),
            "episodes": episodes, "dt": float(env.unwrapped.dt)}


def validate(model: LinearModel, episodes: list, horizon: int = 10) -> dict:
    """One-step R^2 per state and open-loop RMSE over ``horizon`` steps, per state."""
    A, B = model.A, model.B
    r2, errs = [], []
    for ep_x, ep_u in episodes:
        x = torch.as_tensor(ep_x, dtype=torch.float64)
        u = torch.as_tensor(ep_u, dtype=torch.float64)
        pred = x[:-1] @ A.T + u @ B.T
        r2.append((x[1:], pred))
        starts = range(0, len(u) - horizon, horizon)
        for k in starts:
            y = simulate(A[None], B[None], torch.eye(A.shape[0], dtype=torch.float64)[None],
                         x[k][None], u[k:k + horizon][None])[0]
            errs.append((y - x[k + 1:k + horizon + 1]).numpy())
    true = torch.cat([t for t, _ in r2])
    pred = torch.cat([p for _, p in r2])
    ss_res = ((true - pred) ** 2).sum(0)
    ss_tot = ((true - true.mean(0)) ** 2).sum(0)
    rmse = np.sqrt(np.mean(np.concatenate(errs) ** 2, axis=0)) if errs else np.full(4, np.nan)
    return {"one_step_r2": dict(zip(STATE_NAMES, (1 - ss_res / ss_tot).tolist(), strict=True)),
            f"rmse_over_{horizon}_steps": dict(zip(STATE_NAMES, rmse.tolist(), strict=True))}


def identify(episodes: int = 6, validation_episodes: int = 2, excitation: float = 0.25) -> dict:
    """Fit on ``episodes`` seeds from 20,000, validate on the next ``validation_episodes``."""
    fit_seeds = list(range(FIRST_SEED, FIRST_SEED + episodes))
    val_seeds = list(range(FIRST_SEED + episodes, FIRST_SEED + episodes + validation_episodes))
    log = log_transitions(fit_seeds, excitation)
    x = torch.as_tensor(log["x"])
    y = x[:, [0, 2]]
    model = fit_linear_model(x, torch.as_tensor(log["u"]), torch.as_tensor(log["x_next"]), y, log["dt"])
    held_out = log_transitions(val_seeds, excitation)
    return {
        "A": model.A.tolist(), "B": model.B.tolist(), "C": model.C.tolist(), "dt": model.dt,
        "state": list(STATE_NAMES), "input": ["roll_stick", "pitch_stick"], "output": list(OUTPUT_NAMES),
        "fit_seeds": fit_seeds, "validation_seeds": val_seeds, "samples": int(len(x)),
        "excitation": excitation, "validation": validate(model, held_out["episodes"]),
        "command": f"python -m guardian_policy.coop.identify_fixed_wing --episodes {episodes}",
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=6, help="identification flights (default 6)")
    parser.add_argument("--validation-episodes", type=int, default=2, help="held-out flights (default 2)")
    parser.add_argument("--excitation", type=float, default=0.25, help="stick excitation (default 0.25)")
    parser.add_argument("--out", default=str(MODEL_PATH), help="where to write the model JSON")
    args = parser.parse_args(argv)
    record = identify(args.episodes, args.validation_episodes, args.excitation)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record["validation"], indent=2))
    return record


if __name__ == "__main__":
    main()
