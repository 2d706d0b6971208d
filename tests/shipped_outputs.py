"""Stored inputs and outputs of the shipped policies, for a test that holds on any CPU.

A closed-loop flight is chaotic: float kernels that differ in the last bit between CPUs
(oneDNN, MKL, ATen, numpy and Embree dispatch on the instruction set) give another flight
from the same seed. The networks themselves are not chaotic: fed the same frames, a policy's
actions and attention agree across CPUs to about 1e-6. So each shipped policy has a file
``tests/data/shipped_outputs/<name>.safetensors`` holding the first :data:`FRAMES` frames of
its held-out seed 0 (as its model-card evaluation flew it: its own env, itself at the stick)
and what the policy answered, step by step as the control loop calls it (batch 1, the
recurrent state carried, ``is_init`` on the first frame):

===================  =======================  =================================================
tensor               shape                    meaning
===================  =======================  =================================================
``observation``      (T, C, H, W)             the frames: float32 in [0, 1], or uint8 (ForestTarget's
                                              RGB, to keep the file small; divide by 255)
``state``            (T, S_env) float32       the env's state vector beside each frame
``action``           (T, action_dim) float32  the policy's action
``attention_center`` (T, 2) float32           its saliency's weighted center (x, y)
``saliency``         (T, H, W) float16        its VisualBackProp map
===================  =======================  =================================================

Regenerate (after retraining a shipped policy, and only then)::

    python tests/shipped_outputs.py            # every shipped policy
    python tests/shipped_outputs.py canyon_cfc
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

REPO = Path(__file__).resolve().parents[1]
OUT_DIR = REPO / "tests" / "data" / "shipped_outputs"
FRAMES = {"guardian_policy/CanyonRun-v0": 48, "guardian_policy/ForestTarget-v0": 8}
"""Frames stored per env (the forest's 72 x 128 images are 15x the canyon's)."""
DEFAULT_ENV = {"env_id": "guardian_policy/CanyonRun-v0", "env_kwargs": {"mode": "regular"}}
"""What evaluations stored before the env was recorded with them flew."""


def held_out_env(name: str) -> dict:
    """``{"env_id", "env_kwargs", "reset_options"}`` of the shipped policy's held-out test."""
    summary = json.loads((REPO / "guardian_policy" / "pretrained" / name / "training_summary.json").read_text())
    test = summary.get("test_closed_loop")
    if test is None:
        raise ValueError(f"{name} ships without its held-out evaluation (training_summary.json).")
    env = test.get("env") or DEFAULT_ENV
    return {"env_id": env["env_id"], "env_kwargs": dict(env.get("env_kwargs") or {}),
            "reset_options": env.get("reset_options"), "test": test}


@torch.no_grad()
def step_outputs(policy, observation: torch.Tensor, state: torch.Tensor) -> dict[str, torch.Tensor]:
    """The policy stepped over ``observation`` (T, C, H, W) and ``state`` (T, S_env) as the
    control loop steps it: batch 1, the recurrent state carried. Returns ``action`` (T, A),
    ``attention_center`` (T, 2) and ``saliency`` (T, H, W)."""
    out: dict[str, list[torch.Tensor]] = {"action": [], "attention_center": [], "saliency": []}
    recurrent = None
    for t in range(observation.shape[0]):
        td = TensorDict({"observation": observation[t:t + 1], "state": state[t:t + 1],
                         "is_init": torch.tensor([[t == 0]])}, [1])
        if recurrent is not None:
            td["recurrent_state"] = recurrent
        policy(td)
        recurrent = td["next", "recurrent_state"]
        for key in out:
            out[key].append(td[key][0])
    return {k: torch.stack(v) for k, v in out.items()}


def record_frames(name: str) -> tuple[torch.Tensor, torch.Tensor]:
    """The first frames of ``name``'s held-out seed 0 with itself flying: observation
    (T, C, H, W) (float32, or uint8 for RGB) and state (T, S_env)."""
    from guardian_policy.pilots import NetworkPilot
    from guardian_policy.policies import GuardianPolicy
    from guardian_policy.training.evaluation import episode_options, image_key, make_eval_env

    flown = held_out_env(name)
    policy = GuardianPolicy.from_pretrained(name, write_saliency=False)
    env = make_eval_env(flown["env_id"], flown["env_kwargs"])
    key = image_key(env, policy.config.image_shape, None)
    pilot = NetworkPilot(policy, observation_key=key, dt=1.0 / policy.config.fps)
    options = episode_options(flown["reset_options"], 0)
    obs, info = env.reset(seed=0) if options is None else env.reset(seed=0, options=options)
    pilot.reset(0)
    images, states = [], []
    for _ in range(FRAMES[flown["env_id"]]):
        images.append(np.asarray(obs[key], np.float32))
        states.append(np.asarray(obs["state"], np.float32))
        obs, _, terminated, truncated, info = env.step(pilot.act(obs, info))
        if terminated or truncated:
            break
    env.close()
    image = torch.from_numpy(np.stack(images))
    if flown["env_id"].endswith("ForestTarget-v0"):
        image = torch.round(image * 255.0).to(torch.uint8)
    return image, torch.from_numpy(np.stack(states))


def as_float(observation: torch.Tensor) -> torch.Tensor:
    """Stored frames as the policy reads them: float32 in [0, 1]."""
    return observation.float() / 255.0 if observation.dtype == torch.uint8 else observation


def write(name: str) -> Path:
    """Record ``name``'s frames, step the policy over them and store both."""
    from safetensors.torch import save_file

    from guardian_policy.policies import GuardianPolicy

    observation, state = record_frames(name)
    policy = GuardianPolicy.from_pretrained(name).eval()
    out = step_outputs(policy, as_float(observation), state)
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    path = OUT_DIR / f"{name}.safetensors"
    save_file({"observation": observation, "state": state, "action": out["action"],
               "attention_center": out["attention_center"],
               "saliency": out["saliency"].to(torch.float16)}, str(path),
              metadata={"policy": name, "cpu_capability": torch.backends.cpu.get_cpu_capability()})
    return path


if __name__ == "__main__":
    from guardian_policy.policies import available_pretrained

    torch.set_num_threads(1)
    for policy_name in sys.argv[1:] or available_pretrained():
        print(write(policy_name))
