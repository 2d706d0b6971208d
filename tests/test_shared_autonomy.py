"""SharedAutonomyPolicy and its gymnasium / TorchRL integrations, against closed forms."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential

from guardian_policy.coop import CooperativeQP, InterventionSwitch, SwitchConfig, SwitchReason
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


_CARRIED: dict[int, TensorDict] = {}


def step(policy, obs, u_R, gaze, is_init):
    """One step of ``policy`` from the states its last step here wrote (as ``step_mdp``
    carries them), a flight of its own per batch entry."""
    td = TensorDict({"observation": obs, "pilot_gaze": gaze, "is_init": is_init}, [obs.shape[0]])
    last = _CARRIED.get(id(policy))
    if last is not None and last.batch_size == td.batch_size:
        td.update(last.exclude("is_init"))
    if u_R is not None:
        td["pilot_action"] = u_R
    out = policy(td)
    _CARRIED[id(policy)] = policy.carry_over(out)
    return out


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
    from torchrl.modules.utils import get_primers_from_module

    env = TransformedEnv(GymEnv("guardian_policy_test/DotEnv-v0"), Compose(InitTracker(), get_primers_from_module(policy)))
    rollout = env.rollout(6, TensorDictSequential(pilot, gaze, policy))
    assert rollout["action"].shape == (6, 2)
    assert rollout["intervention"].shape == (6,)
    assert torch.isfinite(rollout["action"]).all()
    # the recurrent state travels from step to step through the primer's key
    assert not torch.equal(rollout["recurrent_state"][1], rollout["recurrent_state"][0])


def _wrapper(pilot, guardian=None, **switch):
    torch.manual_seed(0)
    guardian = guardian or GuardianPolicy(GuardianConfig())
    wrapped = SharedAutonomyWrapper(DotEnv(), guardian, pilot, switch=SwitchConfig(**{"dt": 0.05, **switch}))
    wrapped.reset(seed=0)
    return wrapped


BAD_COMMANDS = [
    (None, "missing"), ("0.5", "type"), (["0.1", "0.2"], "type"), (object(), "type"),
    ({"roll": 0.1}, "type"), (True, "type"), ([[0.1], [0.2, 0.3]], "type"),
    (np.zeros(3), "shape"), (np.zeros(1), "shape"), ([], "shape"),
    (np.array([np.nan, 0.0]), "not finite"), (np.array([np.inf, 0.0]), "not finite"),
    (np.array([3.0, 0.0]), "out of bounds"),
]


@pytest.mark.parametrize("command, reason", BAD_COMMANDS)
def test_gym_wrapper_hands_any_unusable_command_to_the_guardian(command, reason):
    # d_f = 2 exceeds every distance in the unit square: only the fallback intervenes
    wrapped = _wrapper(Scripted([command, np.array([0.2, 0.1])], (0.5, 0.5)), d_f=2.0)
    env = wrapped.env
    bad = wrapped.step()[4]["shared_autonomy"]
    assert bad["pilot_fallback"] and bad["pilot_fallback_reason"] == reason
    assert bad["intervention"] == 1.0 and not bad["guardian_fallback"]
    # u_R := u_G, so the QP's answer is the guardian's command, within the action box
    np.testing.assert_allclose(env.received[0], np.clip(bad["guardian_action"], -1, 1), atol=1e-6)
    assert bad["pilot_action"].shape == (2,)
    good = wrapped.step()[4]["shared_autonomy"]  # the next usable command flies again
    assert not good["pilot_fallback"] and good["pilot_fallback_reason"] == ""
    np.testing.assert_allclose(env.received[1], [0.2, 0.1], atol=1e-6)


def _nan_guardian():
    torch.manual_seed(0)
    guardian = GuardianPolicy(GuardianConfig())
    with torch.no_grad():
        guardian.backbone.convs[0].weight[0, 0, 0, 0] = math.nan
    return guardian


def test_an_unusable_guardian_holds_the_pilots_command():
    # the gaze looks at a corner: a working guardian would intervene (d_f = 0.01)
    commands = [np.array([0.3, -0.2])] * 3 + [None]
    wrapped = _wrapper(Scripted(commands, (0.0, 0.0)), guardian=_nan_guardian(), d_f=0.01)
    infos = [wrapped.step()[4]["shared_autonomy"] for _ in range(4)]
    # NaN weights, then the NaN recurrent state they leave: every step falls back, none crashes
    for info, u in zip(infos[:3], wrapped.env.received[:3], strict=True):
        assert info["guardian_fallback"] and not info["pilot_fallback"] and info["intervention"] == 0.0
        assert np.isnan(info["guardian_action"]).all()
        np.testing.assert_allclose(u, [0.3, -0.2], atol=1e-6)
    # neither command usable: the neutral stick, the middle of the action box
    assert infos[3]["guardian_fallback"] and infos[3]["pilot_fallback"]
    np.testing.assert_allclose(wrapped.env.received[3], [0.0, 0.0], atol=1e-6)


def test_a_guardian_nan_saliency_alone_also_holds_the_pilot():
    policy = make_policy(d_f=0.01)

    def nan_saliency(module, args, out):
        out.set("saliency", torch.full_like(out.get("saliency"), math.nan))

    policy.guardian.register_forward_hook(nan_saliency)
    obs, u_R = torch.rand(1, 3, 19, 33), torch.tensor([[0.3, -0.2]])
    out = step(policy, obs, u_R, torch.tensor([[0.0, 0.0, 1.0]]), torch.ones(1, 1, dtype=torch.bool))
    assert bool(out["guardian_fallback"][0]) and out["intervention"][0] == 0.0
    assert torch.isfinite(out["guardian_action"]).all()  # the action was fine, its attention not
    torch.testing.assert_close(out["action"], u_R, atol=1e-6, rtol=0)


def test_a_lost_recurrent_state_restarts_the_guardian_and_the_pilot_flies_that_step():
    policy = make_policy()
    obs, u_R = torch.rand(2, 3, 19, 33), torch.tensor([[0.3, -0.2], [0.1, 0.4]])
    gaze = torch.tensor([[0.5, 0.5, 1.0]] * 2)
    first = step(policy, obs, u_R, gaze, torch.ones(2, 1, dtype=torch.bool))
    state = first["next", "recurrent_state"].clone()
    state[1] = math.nan
    td = TensorDict({"observation": obs, "pilot_gaze": gaze, "is_init": torch.zeros(2, 1, dtype=torch.bool),
                     "pilot_action": u_R, "recurrent_state": state}, [2])
    out = policy(td)
    assert out["guardian_fallback"].tolist() == [False, True]
    torch.testing.assert_close(out["action"][1], u_R[1], atol=1e-6, rtol=0)
    # the restarted entry is the guardian from its start state, as a fresh flight would be
    fresh = policy.guardian(TensorDict({"observation": obs[1:], "is_init": torch.ones(1, 1, dtype=torch.bool)}, [1]))
    torch.testing.assert_close(out["guardian_action"][1], fresh["action"][0])
    torch.testing.assert_close(out["next", "recurrent_state"][1], fresh["next", "recurrent_state"][0])


def test_malformed_tensordicts_are_refused_with_the_key_named():
    policy = make_policy()
    empty = TensorDict({"observation": torch.rand(0, 3, 19, 33), "pilot_gaze": torch.zeros(0, 3),
                        "pilot_action": torch.zeros(0, 2)}, [0])
    with pytest.raises(ValueError, match=r"non-empty batch\). Got batch size \(0,\)"):
        policy(empty)
    obs = torch.rand(2, 3, 19, 33)
    with pytest.raises(ValueError, match=r"pilot_action must have shape \(\*batch, m\) = \(2, 2\). "
                                         r"Got shape \(2, 3\)"):
        step(policy, obs, torch.zeros(2, 3), torch.zeros(2, 3), torch.ones(2, 1, dtype=torch.bool))
    gazed = TensorDict({"observation": obs, "pilot_gaze": torch.zeros(2, 3), "pilot_action": torch.zeros(2, 2)}, [2])
    with pytest.raises(ValueError, match=r"pilot_gaze_age must have shape \(2,\)"):
        policy(gazed.clone().set("pilot_gaze_age", torch.zeros(2, 5)))
    with pytest.raises(TypeError, match="pilot_gaze_age must be floating seconds. Got torch.int64"):
        policy(gazed.clone().set("pilot_gaze_age", torch.zeros(2, dtype=torch.int64)))


class FrozenGaze(Scripted):
    """A gaze source that stops at ``t_stop``: its last sample stays valid and grows old."""

    t_stop = 0.1

    def gaze(self, t):
        return GazeSample(min(t, self.t_stop), *self.gaze_xy, True)


def test_gym_wrapper_ages_gaze_on_its_clock_and_hands_over_when_too_old():
    wrapped = _wrapper(FrozenGaze([np.array([0.1, 0.0])], (0.5, 0.5)), d_f=2.0, max_stale_s=0.2)
    infos = [wrapped.step()[4]["shared_autonomy"] for _ in range(9)]
    ages = [max(0.0, 0.05 * k - FrozenGaze.t_stop) for k in range(9)]
    np.testing.assert_allclose([i["attention_age"] for i in infos], ages, atol=1e-6)
    # the sample is trusted up to an age of max_stale_s (t = 0.3), not beyond
    assert [i["intervention"] for i in infos] == [0.0] * 7 + [1.0] * 2
    assert infos[7]["switch_reason"] == "STALE_TIMEOUT" and not infos[7]["pilot_fallback"]


def test_simulated_and_mouse_gaze_are_fresh_by_the_same_rule():
    from guardian_policy.pilots.gaze_model import GazeModel
    from guardian_policy.pilots.human_input import KeyboardPilot
    from guardian_policy.pilots.live_gaze import MouseGaze

    class EyePilot(Scripted):
        def __init__(self):
            super().__init__([np.zeros(2)], (0.5, 0.5))
            self.eye = GazeModel(np.random.default_rng(0), rate_hz=60.0, fixation_s=0.3, fixation_noise_deg=1.0,
                                 blink_rate_per_min=15.0, blink_s=0.15, target_weights={"path": 1.0},
                                 fov_deg=(120.0, 60.0))
            self.t = 0.0

        def act(self, observation, info):
            self.eye.advance(self.t, self.t + 0.05, {"path": np.array([0.5, 0.5])}, False)
            self.t += 0.05
            return np.zeros(2, np.float32)

        def gaze(self, t):
            return self.eye.sample(t)

    wrapped = _wrapper(EyePilot(), d_f=2.0, max_stale_s=0.1)
    ages = [wrapped.step()[4]["shared_autonomy"]["attention_age"] for _ in range(20)]
    assert max(ages) <= 1 / 60 + 1e-9  # never older than one tracker period
    mouse = MouseGaze(lambda: (16.0, 9.0), rect=(0, 0, 33, 19), clock=lambda: math.nan)
    wrapped = _wrapper(KeyboardPilot(lambda: set(), dt=0.05, gaze=mouse), d_f=2.0)
    infos = [wrapped.step()[4]["shared_autonomy"] for _ in range(3)]
    assert [i["attention_age"] for i in infos] == [0.0] * 3 and all(i["intervention"] == 0.0 for i in infos)


def test_a_broken_f_R_is_unknown_pilot_attention():
    f_R = _nan_guardian()  # its saliency is NaN, then its recurrent state
    policy = make_policy(f_R=f_R, max_stale_s=0.1)  # two steps of 0.05 s
    obs = torch.rand(1, 3, 19, 33)
    outs, carried = [], TensorDict({}, [1])
    for k in range(4):
        td = carried.update({"observation": obs, "pilot_action": torch.zeros(1, 2),
                             "is_init": torch.tensor([[k == 0]])})
        out = policy(td)
        carried = policy.carry_over(out)
        outs.append(out)
    assert not any(bool(o["pilot_attention_valid"][0]) for o in outs)
    assert all(math.isnan(float(o["attention_distance"][0])) for o in outs)
    # held for max_stale_s, then the guardian takes over, as for lost gaze
    assert [float(o["intervention"][0]) for o in outs] == [0.0, 0.0, 1.0, 1.0]


# ------------------------------------------------- the decision state in the tensordict


def _flights(B, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({"observation": torch.rand(B, 3, 19, 33, generator=g),
                       "pilot_action": torch.rand(B, 2, generator=g) * 2 - 1,
                       "pilot_gaze": torch.cat([torch.rand(B, 2, generator=g), torch.ones(B, 1)], -1),
                       "is_init": torch.ones(B, 1, dtype=torch.bool)}, [B])


def test_any_batch_size_at_any_call_with_nothing_to_reset():
    policy = make_policy()
    for B in (2, 5, 1, 2):
        out = policy(_flights(B, seed=B))
        assert out["intervention"].shape == (B,)
        for key in ("switch_intervention", "switch_dwell_left", "switch_stale_steps"):
            assert out["next", key].shape == (B, 1)
    # the module keeps no per-flight state: a step depends only on its tensordict
    again = make_policy()(_flights(5, seed=5))
    assert torch.equal(policy(_flights(5, seed=5))["intervention"], again["intervention"])


def test_is_init_restarts_the_carried_switch_per_flight():
    policy = make_policy(d_f=0.1)
    td = _flights(2)
    td["pilot_gaze"] = torch.tensor([[0.0, 0.0, 1.0]] * 2)  # far from any center: the guardian
    first = policy(td.clone())
    assert first["intervention"].tolist() == [1.0, 1.0]
    nxt = policy.carry_over(first).update({k: td[k] for k in ("observation", "pilot_action")})
    nxt["pilot_gaze"] = torch.tensor([[math.nan, math.nan, 0.0]] * 2)  # gaze lost: the last I holds
    nxt["is_init"] = torch.tensor([[True], [False]])
    out = policy(nxt)
    # flight 0 starts again (pilot in control), flight 1 holds the guardian's decision
    assert out["intervention"].tolist() == [0.0, 1.0]
    assert out["switch_reason"].tolist() == [SwitchReason.STALE_HOLD] * 2


def test_recurrent_mode_equals_stepping():
    from torchrl.modules import set_recurrent_mode

    from guardian_policy.coop.gates import TimeToCollisionGate

    torch.manual_seed(3)
    f_R = GuardianPolicy(GuardianConfig(hidden_size=12))
    policies = [make_policy(d_f=0.12, f_R=f_R), make_policy(d_f=0.12)]
    ttc = make_policy()
    policies.append(SharedAutonomyPolicy(ttc.guardian, ttc.attention, ttc.switch, ttc.qp,
                                         gate=TimeToCollisionGate(0.5, 100.0, 100.0, min_dwell_s=0.1, dt=0.05)))
    B, T = 3, 7
    g = torch.Generator().manual_seed(0)
    seq = TensorDict({"observation": torch.rand(B, T, 3, 19, 33, generator=g),
                      "pilot_action": torch.rand(B, T, 2, generator=g) * 2 - 1,
                      "pilot_gaze": torch.cat([torch.rand(B, T, 2, generator=g),
                                               (torch.rand(B, T, 1, generator=g) > 0.2).float()], -1),
                      "is_init": torch.zeros(B, T, 1, dtype=torch.bool)}, [B, T])
    seq["is_init"][:, 0] = True
    seq["is_init"][1, 4] = True  # a flight ends inside the sequence
    for policy in policies:
        with torch.no_grad(), set_recurrent_mode(True):
            whole = policy(seq.clone())
        stepped, carried = [], TensorDict({}, [B])
        with torch.no_grad():
            for t in range(T):
                out = policy(carried.update(seq[:, t].clone()))
                stepped.append(out.exclude(*policy.carried_keys))
                carried = policy.carry_over(out)
        stepped = torch.stack(stepped, 1)
        if isinstance(policy.attention, GazeAttention) and policy.gate is None:  # the switch had work
            assert 0 < int(whole["intervention"].sum()) < B * T
        for key in ("action", "intervention", "switch_reason", ("next", "recurrent_state"),
                    *[("next", k) for k in policy.carried_keys]):
            torch.testing.assert_close(whole[key], stepped[key], atol=1e-6, rtol=0)


def test_recurrent_mode_needs_a_time_dimension_and_a_gate_without_observe():
    from torchrl.modules import set_recurrent_mode

    from guardian_policy.coop.gates import ObstacleTimeToCollisionGate

    policy = make_policy()
    with set_recurrent_mode(True), pytest.raises(ValueError, match=r"time dimension.*Got batch_size \(\)"):
        policy(_flights(1)[0])
    p = make_policy()
    gated = SharedAutonomyPolicy(p.guardian, p.attention, p.switch, p.qp, gate=ObstacleTimeToCollisionGate(2.0))
    with set_recurrent_mode(True), pytest.raises(RuntimeError, match="ObstacleTimeToCollisionGate reads the env's info"):
        gated(_flights(2).unsqueeze(-1))


def test_one_primer_per_state_key_f_R_under_its_own():
    """TorchRL's own collector of primers (every submodule's ``make_tensordict_primer``)
    finds each state key exactly once."""
    from torchrl.modules.utils import get_primers_from_module

    from guardian_policy.coop.gates import TimeToCollisionGate

    torch.manual_seed(0)
    f_R = GuardianPolicy(GuardianConfig(hidden_size=12))
    p = make_policy(f_R=f_R)
    policy = SharedAutonomyPolicy(p.guardian, p.attention, p.switch, p.qp,
                                  gate=TimeToCollisionGate(2.0, 100.0, 100.0))
    specs = {}
    for primer in get_primers_from_module(policy):
        for key, spec in primer.primers.items(True, True):
            assert key not in specs, f"{key} primed twice"
            specs[key] = spec
    # the gate decides, so its state is carried and the switch's is not
    assert sorted(specs) == sorted(policy.carried_keys) == sorted([
        "recurrent_state", "pilot_recurrent_state", "gate_on", "gate_dwell_left"])
    assert specs["recurrent_state"].shape[-1] == p.guardian.state_size
    assert specs["pilot_recurrent_state"].shape[-1] == f_R.state_size == 12
    assert specs["gate_on"].dtype == torch.bool and specs["gate_dwell_left"].dtype == torch.int64
    # without a gate the switch's state is
    plain = SharedAutonomyPolicy(p.guardian, p.attention, p.switch, p.qp)
    assert plain.decider is p.switch and sorted(plain.carried_keys) == sorted([
        "recurrent_state", "pilot_recurrent_state", "switch_intervention", "switch_dwell_left",
        "switch_stale_steps"])
