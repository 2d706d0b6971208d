"""CanyonRun-v0 inside gymnasium's AsyncVectorEnv and TorchRL's GymEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import guardian_policy.envs  # noqa: F401  (registers the ids)
from guardian_policy.envs import CANYON_RUN_ID


def _make():
    return gym.make(CANYON_RUN_ID, flight_distance=800.0)


def test_async_vector_env_two_envs():
    envs = gym.vector.AsyncVectorEnv([_make, _make])
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs["raycast"].shape == (2, 3, 19, 33)
        assert obs["state"].shape == (2, 9)
        assert info["position"].shape == (2, 3)
        for _ in range(5):
            obs, r, term, trunc, info = envs.step(np.zeros((2, 2), dtype=np.float32))
        assert r.shape == (2,) and not term.any()
        assert not np.array_equal(info["position"][0], info["position"][1])
    finally:
        envs.close()


def test_torchrl_gym_env_rollout():
    from torchrl.envs import GymEnv

    env = GymEnv(CANYON_RUN_ID, flight_distance=800.0)
    env.set_seed(0)
    td = env.rollout(4)
    assert td["raycast"].shape == (4, 3, 19, 33)
    # TorchRL's GymEnv renames an observation key "state" to "observation".
    assert td["observation"].shape == (4, 9)
    assert td["next", "reward"].shape == (4, 1)
    env.close()


# ---------------------------------------------------------------- the batched CanyonRun
def _assert_same(a, b, where):
    """Bit-identical values: arrays by dtype, shape and bytes, dicts key by key."""
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), where
    else:
        assert type(a) is type(b) and (a == b or (a != a and b != b)), where


def _sub_info(info, i):
    """Sub-env ``i``'s info out of a batched one (the keys its mask says it reported)."""
    out = {}
    for k, v in info.items():
        if k.startswith("_") or not info[f"_{k}"][i]:
            continue
        out[k] = _sub_info(v, i) if isinstance(v, dict) else v[i]
    return out


def _as_single(value, like):
    # batched arrays hold numpy scalars; the single env's info holds Python ones
    return type(like)(value) if isinstance(like, bool | int | float | str) else value


def test_vector_env_is_bit_identical_to_single_envs_with_autoreset():
    from guardian_policy.envs import canyon_vector_env
    from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
    from guardian_policy.envs.canyon.expert import CanyonExpert

    seeds = [3, 11, 7]
    kw = dict(flight_distance=700.0, max_steps=45)  # short: every sub-env ends and autoresets
    vec = canyon_vector_env(3, **kw)
    singles = [CanyonRunEnv(**kw) for _ in seeds]
    experts = [CanyonExpert() for _ in seeds]
    obs, info = vec.reset(seed=seeds)
    done = [False] * 3
    outs = []
    for env, s, ex in zip(singles, seeds, experts, strict=True):
        o, inf = env.reset(seed=s)
        ex.reset()
        outs.append((o, inf))
    ends = 0
    for step in range(110):
        actions = np.zeros((3, 2), dtype=np.float32)
        for i, ex in enumerate(experts):
            o, inf = outs[i]
            _assert_same(obs["raycast"][i], o["raycast"], f"step {step} env {i} raycast")
            _assert_same(obs["state"][i], o["state"], f"step {step} env {i} state")
            sub = _sub_info(info, i)
            _assert_same({k: _as_single(sub[k], inf[k]) for k in sub}, inf, f"step {step} env {i} info")
            actions[i] = ex.act(o, inf)
        obs, r, term, trunc, info = vec.step(actions)
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: this step resets instead
                outs[i] = env.reset()
                experts[i].reset()
                r_s, te_s, tr_s = 0.0, False, False
                done[i] = False
            else:
                o, r_s, te_s, tr_s, inf = env.step(actions[i])
                outs[i] = (o, inf)
                done[i] = te_s or tr_s
                ends += done[i]
            assert (float(r[i]), bool(term[i]), bool(trunc[i])) == (r_s, te_s, tr_s), (step, i)
    assert ends >= 3  # every sub-env ended at least once, and flew on after its autoreset
    vec.close()


def test_vector_env_make_vec_and_spaces():
    vec = gym.make_vec(CANYON_RUN_ID, num_envs=2, vectorization_mode="vector_entry_point",
                       flight_distance=800.0)
    try:
        assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
        obs, info = vec.reset(seed=5)
        assert obs in vec.observation_space and obs["raycast"].shape == (2, 3, 19, 33)
        assert info["world_seed"].tolist() == [5, 6]
        obs, r, term, trunc, info = vec.step(np.zeros((2, 2), dtype=np.float32))
        assert r.shape == term.shape == trunc.shape == (2,) and r.dtype == np.float64
    finally:
        vec.close()


def test_vector_env_rejects_bad_arguments():
    import pytest

    from guardian_policy.envs import canyon_vector_env

    with pytest.raises(ValueError, match="num_envs"):
        canyon_vector_env(0)
    vec = canyon_vector_env(2, flight_distance=800.0)
    with pytest.raises(ValueError, match="seed"):
        vec.reset(seed=[1, 2, 3])
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        vec.step(np.zeros((3, 2)))


def test_disabled_autoreset_resets_only_the_masked_sub_envs_bit_identically():
    """TorchRL's convention: an ended sub-env waits for ``reset(options={"reset_mask": m})``,
    which resets it alone; every flight still matches a single env's, and ``infos=False``
    changes nothing but the (empty) info."""
    import pytest

    from guardian_policy.envs import canyon_vector_env
    from guardian_policy.envs.canyon.canyon_run import CanyonRunEnv
    from guardian_policy.envs.canyon.expert import CanyonExpert

    seeds = [4, 9, 2]
    kw = dict(flight_distance=700.0, max_steps=30)
    vecs = [canyon_vector_env(3, "disabled", **kw), canyon_vector_env(3, "disabled", infos=False, **kw)]
    singles = [CanyonRunEnv(**kw) for _ in seeds]
    experts = [CanyonExpert() for _ in seeds]
    outs = [(vec.reset(seed=seeds)) for vec in vecs]
    assert outs[1][1] == {}
    singles_out = [env.reset(seed=s) for env, s in zip(singles, seeds, strict=True)]
    for ex in experts:
        ex.reset()
    resets = 0
    for step in range(75):
        for i in range(3):
            o = singles_out[i][0]
            for obs, _ in outs:
                _assert_same(obs["raycast"][i], o["raycast"], f"step {step} env {i} raycast")
                _assert_same(obs["state"][i], o["state"], f"step {step} env {i} state")
        actions = np.stack([ex.act(*singles_out[i]) for i, ex in enumerate(experts)]).astype(np.float32)
        results = [vec.step(actions) for vec in vecs]
        ended = np.zeros(3, dtype=bool)
        for i, env in enumerate(singles):
            o, r_s, te_s, tr_s, inf = env.step(actions[i])
            singles_out[i] = (o, inf)
            ended[i] = te_s or tr_s
            for _, r, term, trunc, _ in results:
                assert (float(r[i]), bool(term[i]), bool(trunc[i])) == (r_s, te_s, tr_s), (step, i)
        outs = [(res[0], res[4]) for res in results]
        assert results[1][4] == {}
        if ended.any():
            with pytest.raises(RuntimeError, match="were not reset"):
                vecs[0].step(actions)
            outs = []
            for vec in vecs:
                obs, info = vec.reset(options={"reset_mask": ended.copy()})
                outs.append((obs, info))
            # the reset ones report their info alone; the others keep their last observation
            assert outs[0][1]["_world_seed"].tolist() == ended.tolist()
            for i in np.flatnonzero(ended):
                singles_out[i] = singles[i].reset()
                experts[i].reset()
                resets += 1
    assert resets >= 3  # every sub-env ended and flew on from its reset


def test_disabled_autoreset_arguments_are_checked():
    import pytest

    from guardian_policy.envs import canyon_vector_env

    with pytest.raises(ValueError, match="autoreset_mode must be"):
        canyon_vector_env(2, "same_step")
    with pytest.raises(ValueError, match="infos must be"):
        canyon_vector_env(2, infos=1)
    vec = canyon_vector_env(2, flight_distance=800.0)  # NEXT_STEP resets itself
    with pytest.raises(ValueError, match="needs autoreset_mode=DISABLED"):
        vec.reset(options={"reset_mask": np.array([True, False])})
    vec = canyon_vector_env(2, gym.vector.AutoresetMode.DISABLED, flight_distance=800.0)
    assert vec.metadata["autoreset_mode"] == vec.autoreset_mode == gym.vector.AutoresetMode.DISABLED
    vec.reset(seed=0)
    for bad in (np.array([False, False]), np.array([1, 0]), np.array([True])):
        with pytest.raises(ValueError, match="reset_mask"):
            vec.reset(options={"reset_mask": bad})
