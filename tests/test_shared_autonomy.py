"""SharedAutonomyPolicy and its gymnasium / TorchRL integrations, against closed forms."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential

from guardian_policy.coop import CooperativeQP, InterventionSwitch, SwitchConfig
from guardian_policy.coop.attention_sources import GazeAttention, SaliencyAttention
from guardian_policy.coop.gym_wrapper import SharedAutonomyWrapper
from guardian_policy.coop.shared_autonomy import SharedAutonomyPolicy
from guardian_policy.pilots import GazeSample, Pilot
from guardian_policy.policies import GuardianConfig, GuardianPolicy

QH, QG = 1.0, 4.0


def make_policy(d_f=0.1, max_stale_s=0.1, f_R=None, observation_key="observation"):
    torch.manual_seed(0)
    guardian = GuardianPolicy(GuardianConfig(observation_key=observation_key))
    qp = CooperativeQP(5, Q_h=QH * torch.ones(2), Q_G=QG * torch.ones(2),
                       u_min=-torch.ones(2), u_max=torch.ones(2))
    attention = GazeAttention() if f_R is None else SaliencyAttention(f_R)
    return SharedAutonomyPolicy(guardian, attention,
                                InterventionSwitch(SwitchConfig(d_f=d_f, dt=0.05, max_stale_s=max_stale_s)), qp)


def step(policy, obs, u_R, gaze, is_init):
    td = TensorDict({"observation": obs, "pilot_gaze": gaze, "is_init": is_init}, [obs.shape[0]])
    if u_R is not None:
        td["pilot_action"] = u_R
    return policy(td)


def test_matching_attention_keeps_the_pilot_and_mismatch_blends_in_closed_form():
    policy = make_policy()
    obs = torch.rand(2, 3, 19, 33)
    first = step(policy, obs, torch.zeros(2, 2), torch.tensor([[0.5, 0.5, 1.0]] * 2),
                 torch.ones(2, 1, dtype=torch.bool))
    c_G = first["attention_center"]
    far = (c_G + torch.tensor([0.4, 0.0])).clamp(0, 1)
    gaze = torch.stack([torch.cat([c_G[0], torch.ones(1)]), torch.cat([far[1], torch.ones(1)])])
    u_R = torch.tensor([[0.3, -0.2], [0.3, -0.2]])
    out = step(policy, obs, u_R, gaze, torch.zeros(2, 1, dtype=torch.bool))
    u_G = out["guardian_action"]
    assert out["intervention"].tolist() == [0.0, 1.0]
    torch.testing.assert_close(out["action"][0], u_R[0], atol=1e-6, rtol=0)
    blend = (QH * u_R[1] + QG * u_G[1]) / (QH + QG)
    torch.testing.assert_close(out["action"][1], blend, atol=1e-6, rtol=0)
    assert out["attention_distance"][1] == pytest.approx(float(torch.linalg.norm(far[1] - c_G[1])), abs=1e-6)


@pytest.mark.parametrize("bad", [None, "nan", "range"])
def test_unusable_pilot_command_hands_the_step_to_the_guardian(bad):
    policy = make_policy()
    obs = torch.rand(1, 3, 19, 33)
    u_R = None if bad is None else torch.tensor([[math.nan, 0.0]] if bad == "nan" else [[3.0, 0.0]])
    first = step(policy, obs, torch.zeros(1, 2), torch.tensor([[0.5, 0.5, 1.0]]), torch.ones(1, 1, dtype=torch.bool))
    gaze = torch.cat([first["attention_center"][0], torch.ones(1)])[None]
    out = step(policy, obs, u_R, gaze, torch.zeros(1, 1, dtype=torch.bool))
    assert bool(out["pilot_fallback"][0]) and out["intervention"][0] == 1.0
    torch.testing.assert_close(out["action"], out["guardian_action"], atol=1e-6, rtol=0)
    assert torch.isfinite(out["action"]).all()


def test_lost_gaze_holds_then_intervenes():
    policy = make_policy(max_stale_s=0.1)  # two steps of 0.05 s
    obs = torch.rand(1, 3, 19, 33)
    out = step(policy, obs, torch.zeros(1, 2), torch.tensor([[0.5, 0.5, 1.0]]), torch.ones(1, 1, dtype=torch.bool))
    gaze = torch.cat([out["attention_center"][0], torch.ones(1)])[None]
    out = step(policy, obs, torch.zeros(1, 2), gaze, torch.zeros(1, 1, dtype=torch.bool))
    assert out["intervention"][0] == 0.0
    lost = torch.tensor([[math.nan, math.nan, 0.0]])
    seen = [float(step(policy, obs, torch.zeros(1, 2), lost, torch.zeros(1, 1, dtype=torch.bool))["intervention"][0])
            for _ in range(4)]
    assert seen == [0.0, 0.0, 1.0, 1.0]


def test_saliency_attention_of_f_R():
    torch.manual_seed(1)
    f_R = GuardianPolicy(GuardianConfig())
    policy = make_policy(f_R=f_R)
    obs = torch.rand(2, 3, 19, 33)
    out = step(policy, obs, torch.zeros(2, 2), torch.zeros(2, 3), torch.ones(2, 1, dtype=torch.bool))
    expected = f_R(TensorDict({"observation": obs}, [2]))["attention_center"]
    torch.testing.assert_close(out["pilot_attention_center"], expected)
    d = torch.linalg.vector_norm(expected - out["attention_center"], dim=-1)
    torch.testing.assert_close(out["attention_distance"], d.to(out["attention_distance"].dtype))
    assert ("next", "pilot_recurrent_state") in out.keys(True)


class DotEnv(gym.Env):
    """A bright dot the action moves; observation ``"raycast"`` (3, 19, 33)."""

    metadata = {"render_fps": 20}

    def __init__(self):
        self.observation_space = spaces.Dict({"raycast": spaces.Box(0, 1, (3, 19, 33), np.float32)})
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)
        self.received = []

    def _obs(self):
        img = np.zeros((3, 19, 33), np.float32)
        img[:, int(self.p[1]) % 19, int(self.p[0]) % 33] = 1.0
        return {"raycast": img}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p = np.array([16.0, 9.0])
        return self._obs(), {}

    def step(self, action):
        action = np.asarray(action)
        if not np.all(np.isfinite(action)):
            raise ValueError("action must be finite")
        self.received.append(action.copy())
        self.p += action
        return self._obs(), 0.0, False, False, {}


class Scripted(Pilot):
    def __init__(self, actions, gaze_xy):
        self.actions, self.gaze_xy, self.k = actions, gaze_xy, 0

    def reset(self, seed=None):
        self.k = 0

    def act(self, observation, info):
        a = self.actions[min(self.k, len(self.actions) - 1)]
        self.k += 1
        return a

    def gaze(self, t):
        return GazeSample(t, *self.gaze_xy, True)


def test_gym_wrapper_never_passes_a_nan_command_and_reports_the_fallback():
    env = DotEnv()
    pilot = Scripted([np.array([0.5, 0.0]), np.array([np.nan, 0.0]), np.array([0.2, 0.1])], (0.5, 0.5))
    torch.manual_seed(0)
    wrapped = SharedAutonomyWrapper(env, GuardianPolicy(GuardianConfig()), pilot,
                                    switch=SwitchConfig(d_f=1.0, dt=0.05))  # d_f = 1: never mismatch
    wrapped.reset(seed=0)
    infos = [wrapped.step()[4]["shared_autonomy"] for _ in range(3)]
    assert [i["pilot_fallback"] for i in infos] == [False, True, False]
    assert all(np.all(np.isfinite(a)) for a in env.received)
    np.testing.assert_allclose(env.received[0], [0.5, 0.0], atol=1e-6)  # I = 0: the pilot flies
    np.testing.assert_allclose(env.received[1], infos[1]["guardian_action"], atol=1e-6)
    assert infos[2]["intervention"] == 0.0 and infos[2]["saliency"].shape == (19, 33)


def test_usable_as_a_torchrl_policy_in_a_rollout():
    from torchrl.envs import Compose, GymEnv, InitTracker, TransformedEnv

    gym.register("guardian_policy_test/DotEnv-v0", entry_point=DotEnv, disable_env_checker=True)
    policy = make_policy(d_f=0.2, observation_key="raycast")
    pilot = TensorDictModule(lambda obs: torch.full((*obs.shape[:-3], 2), 0.1), in_keys=["raycast"],
                             out_keys=["pilot_action"])
    gaze = TensorDictModule(lambda obs: torch.tensor([0.5, 0.5, 1.0]).expand(*obs.shape[:-3], 3),
                            in_keys=["raycast"], out_keys=["pilot_gaze"])
    env = TransformedEnv(GymEnv("guardian_policy_test/DotEnv-v0"), Compose(InitTracker(), policy.make_tensordict_primer()))
    rollout = env.rollout(6, TensorDictSequential(pilot, gaze, policy))
    assert rollout["action"].shape == (6, 2)
    assert rollout["intervention"].shape == (6,)
    assert torch.isfinite(rollout["action"]).all()
    # the recurrent state travels from step to step through the primer's key
    assert not torch.equal(rollout["recurrent_state"][1], rollout["recurrent_state"][0])
