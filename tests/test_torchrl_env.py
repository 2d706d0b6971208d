"""torchrl_env: the guardian's keys on both envs, check_env_specs, a rollout flying the
shipped canyon_cfc exactly as NetworkPilot and the gymnasium env do, and the missing-primer
error."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from guardian_policy.envs import CANYON_RUN_ID, FOREST_TARGET_ID, torchrl_env
from guardian_policy.envs.torchrl_adapter import CarriedStateCheck, policy_primers
from guardian_policy.pilots import NetworkPilot
from guardian_policy.policies import GuardianPolicy

SHORT = {"flight_distance": 1200.0}
SEED, STEPS = 5, 40


@pytest.fixture(scope="module")
def canyon_cfc() -> GuardianPolicy:
    return GuardianPolicy.from_pretrained("canyon_cfc").eval()


def _rollout(env, policy, steps: int = STEPS):
    td0 = env.reset(seed=SEED)
    with torch.no_grad():
        return env.rollout(steps, policy, auto_reset=False, tensordict=td0)


def test_keys_and_specs_of_both_envs(canyon_cfc):
    env = torchrl_env(CANYON_RUN_ID, policy=canyon_cfc, **SHORT)
    check_env_specs(env)
    obs = env.observation_spec
    assert obs["observation"].shape == (3, 19, 33) and obs["state"].shape == (9,)
    assert obs["is_init"].shape == (1,) and obs["recurrent_state"].shape == (canyon_cfc.state_size,)
    assert "raycast" not in obs.keys()
    forest = torchrl_env(FOREST_TARGET_ID, resolution=(36, 64))
    check_env_specs(forest)
    assert forest.observation_spec["observation"].shape == (3, 36, 64)
    assert forest.observation_spec["state"].shape == (11,)
    assert set(forest.observation_spec.keys()) == {"observation", "state", "is_init"}


def test_rollout_flies_as_network_pilot_on_the_gym_envs_observations(canyon_cfc):
    td = _rollout(torchrl_env(CANYON_RUN_ID, policy=canyon_cfc, **SHORT), canyon_cfc)
    n = td.shape[0]
    assert n == STEPS
    assert td["is_init"][0].item() and not td["is_init"][1:].any()
    # the renames map the gymnasium entries, not swap them: the same flight, byte for byte
    env = gym.make(CANYON_RUN_ID, **SHORT)
    obs, _ = env.reset(seed=SEED)
    pilot = NetworkPilot(canyon_cfc, observation_key="raycast", dt=env.unwrapped.dt)
    pilot.reset()
    for t in range(n):
        assert np.array_equal(td["observation"][t].numpy(), obs["raycast"])
        assert np.array_equal(td["state"][t].numpy(), obs["state"])
        action = pilot.act(obs, {})
        np.testing.assert_allclose(td["action"][t].numpy(), action, atol=1e-5, rtol=0)
        obs, *_ = env.step(td["action"][t].numpy())
    # and as the policy unrolled by hand over the whole sequence from a zero state
    with torch.no_grad():
        action, states, _ = canyon_cfc.run(td["observation"][None], None, td["is_init"][None, :, 0],
                                           None, td["state"][None])
    np.testing.assert_allclose(td["action"].numpy(), action[0].numpy(), atol=1e-5, rtol=0)
    np.testing.assert_allclose(td["next", "recurrent_state"].numpy(), states[0].numpy(), atol=1e-5, rtol=0)
    assert td["recurrent_state"][1:].abs().max() > 0  # the memory was carried


def test_a_vector_env_is_one_batched_env_flying_each_sub_env_as_a_single_one(canyon_cfc):
    """``torchrl_env(canyon_vector_env(N, "disabled"))``: batch size ``(N,)``; each row is the
    flight of a single gymnasium env given that row's actions, ended rows reset alone
    (``is_init`` there, the memory restarted), and the actions are the policy's own."""
    from guardian_policy.envs import canyon_vector_env
    from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv

    n, steps, kw = 3, 45, {"flight_distance": 1200.0, "max_steps": 20}
    env = torchrl_env(canyon_vector_env(n, "disabled", infos=False, **kw), policy=canyon_cfc)
    assert env.batch_size == (n,)
    check_env_specs(env)
    td0 = env.reset(seed=SEED)
    with torch.no_grad():
        td = env.rollout(steps, canyon_cfc, auto_reset=False, tensordict=td0,
                         break_when_any_done=False)
    assert td.shape == (n, steps)
    done = td["next", "done"][..., 0]
    assert (done.sum(1) >= 2).all()  # every row ended twice and was reset in place
    for i in range(n):
        single = CanyonRunEnv(**kw)
        obs, _ = single.reset(seed=SEED + i)
        for t in range(steps):
            assert np.array_equal(td["observation"][i, t].numpy(), obs["raycast"]), (i, t)
            assert np.array_equal(td["state"][i, t].numpy(), obs["state"]), (i, t)
            assert bool(td["is_init"][i, t]) == (t == 0 or bool(done[i, t - 1]))
            obs, r, term, trunc, _ = single.step(td["action"][i, t].numpy())
            assert float(td["next", "reward"][i, t]) == np.float32(r)
            assert bool(done[i, t]) == (term or trunc)
            if term or trunc:
                obs, _ = single.reset()
        # the batched forward is the policy's, row by row, restarted at each is_init
        with torch.no_grad():
            action, _, _ = canyon_cfc.run(td["observation"][i][None], None, td["is_init"][i][None, :, 0],
                                          None, td["state"][i][None])
        np.testing.assert_allclose(td["action"][i].numpy(), action[0].numpy(), atol=1e-5, rtol=0)


def test_a_vector_env_that_resets_itself_is_refused():
    from guardian_policy.envs import canyon_vector_env

    with pytest.raises(ValueError, match="autoreset_mode=DISABLED"):
        torchrl_env(canyon_vector_env(2, flight_distance=800.0))


def test_without_the_primer_a_step_fails_and_names_the_fix(canyon_cfc):
    env = torchrl_env(CANYON_RUN_ID, **SHORT)
    with pytest.raises(ValueError, match=r"'next', 'recurrent_state'.*get_primers_from_module"):
        _rollout(env, canyon_cfc, 3)
    # a primer appended afterwards counts (the check reads the specs of the whole env)
    env.append_transform(canyon_cfc.make_tensordict_primer())
    assert _rollout(env, canyon_cfc, 3).shape == (3,)


def test_unchecked_without_the_primer_the_memory_is_lost_as_documented(canyon_cfc):
    primed = _rollout(torchrl_env(CANYON_RUN_ID, policy=canyon_cfc, **SHORT), canyon_cfc)
    lost = _rollout(torchrl_env(CANYON_RUN_ID, check_carried_state=False, **SHORT), canyon_cfc)
    assert "recurrent_state" not in lost.keys()  # every step started from zeros
    n = min(primed.shape[0], lost.shape[0])
    assert float((primed["action"][:n] - lost["action"][:n]).abs().max()) > 1e-2


def test_arguments_are_checked(canyon_cfc):
    with pytest.raises(ValueError, match=r"policy reads \['observation'\]"):
        torchrl_env(CANYON_RUN_ID, policy=canyon_cfc, observation_key="pixels", **SHORT)
    with pytest.raises(ValueError, match="image_key must be an entry"):
        torchrl_env(CANYON_RUN_ID, image_key="camera", **SHORT)
    with pytest.raises(ValueError, match="must differ"):
        torchrl_env(CANYON_RUN_ID, observation_key="x", state_key="x", **SHORT)
    with pytest.raises(TypeError, match="transforms must be TorchRL Transforms"):
        torchrl_env(CANYON_RUN_ID, transforms=[lambda td: td], **SHORT)
    with pytest.raises(ValueError, match="Dict observation"):
        torchrl_env("Pendulum-v1")
    # other keys, as a policy configured for them would read
    env = torchrl_env(CANYON_RUN_ID, observation_key="pixels", state_key="instruments", **SHORT)
    assert {"pixels", "instruments"} <= set(env.observation_spec.keys())
    assert isinstance(env.transform[-1], CarriedStateCheck)


def test_policy_primers_one_per_key_and_two_owners_of_a_key_refused():
    from tensordict.nn import TensorDictSequential

    from guardian_policy.policies import GuardianConfig

    a, b = GuardianPolicy(GuardianConfig(hidden_size=8)), GuardianPolicy(GuardianConfig(hidden_size=12))
    assert policy_primers(None) == [] and len(policy_primers(a)) == 1
    with pytest.raises(ValueError, match="both prime 'recurrent_state'"):
        policy_primers(TensorDictSequential(a, b))
    b.recurrent_state_key = "other_state"
    primers = policy_primers(TensorDictSequential(a, b))
    sizes = {k: spec.shape[-1] for p in primers for k, spec in p.primers.items(True, True)}
    assert sizes == {"recurrent_state": 8, "other_state": 12}
