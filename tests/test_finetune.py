"""Closed-loop fine-tuning (``guardian-policy finetune``): the actor is the guardian, PPO learns,
runs resume, the checkpoints load and fly as plain guardians.

A toy env written here (a user's env: gymnasium id and EnvSpec registered by the test, an
expert that knows the target) keeps the learning tests small: the reward is highest at one
stick position that the image does not reveal, so only the return can teach it.
"""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from guardian_policy.envs import CANYON_RUN_ID, EnvSpec, env_spec, register_env
from guardian_policy.envs.canyon.privileged import PRIVILEGED_SIZE, privileged_state
from guardian_policy.pilots import NetworkPilot, fly
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.training.finetune import finetune, next_flights
from guardian_policy.training.finetune_config import FinetuneConfig, parse_finetune_config
from guardian_policy.training.finetune_env import (
    FLIGHT_KEY,
    PRIVILEGED_KEY,
    TEACHER_KEY,
    TeacherFlights,
)
from guardian_policy.training.finetune_modules import (
    LOG_PROB_KEY,
    actor_guardian,
    actor_policy,
    anchor_loss,
    exploration_log_scale,
    guardian_actor,
    teacher_loss,
)
from guardian_policy.utils.recipes import RecipeError

TOY_ID = "finetune_toy/Target-v0"
TARGET = 0.6
STEPS = 16


class Target(gym.Env):
    """Hold the stick at TARGET (unseen): reward ``-(a - TARGET)^2`` a step; below -0.9 crashes."""

    metadata = {"render_fps": 10}
    dt = 0.1

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Dict({
            "camera": gym.spaces.Box(0.0, 1.0, (3, 8, 8), np.float32),
            "state": gym.spaces.Box(-10.0, 10.0, (2,), np.float32)})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self):
        img = np.zeros((3, 8, 8), np.float32)
        img[0, self.t % 8, :] = 1.0
        return {"camera": img, "state": np.array([self.t / STEPS, self.noise], np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.noise = 0, float(self.np_random.uniform(-0.1, 0.1))
        return self._obs(), {"crash": False}

    def step(self, action):
        a = float(np.asarray(action).reshape(-1)[0])
        self.t += 1
        crash = a < -0.9
        return self._obs(), -(a - TARGET) ** 2, crash, self.t >= STEPS, {"crash": crash, "seed_noise": self.noise}


class TargetExpert:
    def reset(self, seed=None):
        pass

    def act(self, observation, info):
        return np.array([TARGET], np.float32)


if TOY_ID not in gym.registry:
    gym.register(TOY_ID, entry_point=Target)
register_env(EnvSpec(env_id=TOY_ID, name="Target", image_key="camera", action_names=("stick",),
                     expert=TargetExpert, reserved_seeds=((100, 199, "validation"),)), replace=True)


@pytest.fixture(scope="module")
def toy_policy(tmp_path_factory):
    """An untrained guardian for the toy env, saved as a folder."""
    torch.manual_seed(0)
    config = GuardianConfig(image_shape=(3, 8, 8), conv_layers=[[4, 3, 1]], dense_units=8, hidden_size=8,
                            action_dim=1, action_low=[-1.0], action_high=[1.0], fps=10.0)
    folder = tmp_path_factory.mktemp("toy") / "policy"
    GuardianPolicy(config, write_saliency=False).save_pretrained(folder)
    return folder


def toy_config(policy, out, **overrides) -> FinetuneConfig:
    argv = [f"--init_from={policy}", f"--output_dir={out}", f"--collect.env_id={TOY_ID}",
            "--collect.env_kwargs={}", "--collect.num_envs=2", "--collect.parallel=false",
            "--collect.frames_per_batch=64", "--collect.first_seed=1000", "--ppo.sequence_length=8",
            "--ppo.minibatch_sequences=4", "--ppo.critic_warmup=0", f"--eval.env_id={TOY_ID}",
            "--eval.env_kwargs={}", "--eval.first_seed=100", "--eval.episodes=0", "--progress=false",
            "--teacher.anchor_weight=0.0"]
    argv += [f"--{k}={v}" for k, v in overrides.items()]
    return parse_finetune_config(argv)


def train_lines(run) -> list[dict]:
    lines = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    return [r for r in lines if r["kind"] == "train"]


# --- the actor is the guardian ---

def test_the_actors_deterministic_action_is_the_guardians():
    """TanhNormal's deterministic sample, mid + half_width x tanh(loc), is the shipped guardian's
    own action, at batch 5 and over a sequence in recurrent mode (float32: equal to 1e-6)."""
    guardian, reference = actor_policy("canyon_cfc"), GuardianPolicy.from_pretrained("canyon_cfc", write_saliency=False)
    actor = guardian_actor(guardian, 0.1)
    gen = torch.Generator().manual_seed(0)
    td = TensorDict({"observation": torch.rand(5, 3, 19, 33, generator=gen),
                     "state": 0.3 * torch.randn(5, 9, generator=gen)}, [5])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        mean = actor(td.clone())["action"]
        seq = TensorDict({"observation": torch.rand(2, 6, 3, 19, 33, generator=gen),
                          "state": 0.3 * torch.randn(2, 6, 9, generator=gen),
                          "is_init": torch.zeros(2, 6, 1, dtype=torch.bool)}, [2, 6])
        with set_recurrent_mode(True):
            seq_mean, seq_ref = actor(seq.clone())["action"], reference(seq.clone())["action"]
    torch.testing.assert_close(mean, reference(td.clone())["action"], atol=1e-6, rtol=0)
    torch.testing.assert_close(seq_mean, seq_ref, atol=1e-6, rtol=0)


def test_sampled_actions_spread_by_the_exploration_scale():
    """With sigma = 0.1 the pre-tanh samples atanh(a) scatter around loc with standard deviation 0.1
    (20,000 draws: within 3%), and the stored log-probability is TanhNormal's density."""
    guardian = actor_policy("canyon_cfc")
    actor = guardian_actor(guardian, 0.1)
    td = TensorDict({"observation": torch.full((1, 3, 19, 33), 0.2), "state": torch.zeros(1, 9)}, [1])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = actor(td.expand(20_000).clone())
    z = torch.atanh(out["action"].clamp(-1 + 1e-6, 1 - 1e-6))
    assert torch.allclose(z.std(0), torch.full((2,), 0.1), rtol=0.03)
    torch.testing.assert_close(z.mean(0), out["loc"][0], atol=3e-3, rtol=0)
    # the density of a = tanh(u), u ~ N(loc, 0.1): N(u) / (1 - a^2), summed over the two entries
    normal = torch.distributions.Normal(out["loc"][:5], 0.1)
    expected = (normal.log_prob(z[:5]) - torch.log1p(-out["action"][:5] ** 2)).sum(-1)
    torch.testing.assert_close(out[LOG_PROB_KEY][:5], expected, atol=2e-3, rtol=0)


def test_the_guardian_writes_its_head_output_and_can_leave_the_action_out():
    """head_output_key adds the head's raw output (for tanh: atanh of the action) to out_keys
    and the tensordict; action_key=None leaves "action" unwritten; clashing keys are refused."""
    policy = GuardianPolicy(GuardianConfig(), head_output_key="loc", action_key=None, write_saliency=False)
    out = policy(TensorDict({"observation": torch.rand(3, 3, 19, 33)}, [3]))
    assert "action" not in out.keys() and "action" not in policy.out_keys and "loc" in policy.out_keys
    plain = GuardianPolicy(GuardianConfig(), write_saliency=False)
    plain.load_state_dict(policy.state_dict())
    action = plain(TensorDict({"observation": out["observation"]}, [3]))["action"]
    torch.testing.assert_close(torch.tanh(out["loc"]), action, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="head_output_key must differ"):
        GuardianPolicy(GuardianConfig(), head_output_key="action")
    with pytest.raises(ValueError, match="action_key must be None or"):
        GuardianPolicy(GuardianConfig(), action_key="")


def test_the_actor_refuses_a_binned_guardian_or_one_that_writes_its_action():
    binned = GuardianPolicy(GuardianConfig(action_head="binned"), head_output_key="loc", action_key=None)
    with pytest.raises(ValueError, match="action_head 'tanh'"):
        guardian_actor(binned, 0.1)
    with pytest.raises(ValueError, match="action_key=None"):
        guardian_actor(GuardianPolicy(GuardianConfig(), head_output_key="loc"), 0.1)
    with pytest.raises(ValueError, match="init_scale"):
        guardian_actor(actor_policy("canyon_cfc"), 0.0)


# --- the flights it learns from ---

def test_teacher_flights_stream_seeds_per_worker_and_penalize_crashes():
    """Worker 1 of 3 flies flights 1, 4, 7 (seeds first_seed + k); a crashing step's reward
    loses crash_penalty; the teacher's label and the critic's state ride in the observation."""
    env = TeacherFlights(gym.make(TOY_ID), first_seed=500, worker=1, workers=3, crash_penalty=2.0)
    flights = []
    for _ in range(3):
        obs, _ = env.reset(seed=12345)  # ignored: the stream decides
        flights.append(int(obs[FLIGHT_KEY][0]))
        assert obs[TEACHER_KEY].tolist() == pytest.approx([TARGET])
        # no EnvSpec.privileged_state: the critic reads the env's state vector
        np.testing.assert_array_equal(obs[PRIVILEGED_KEY], obs["state"])
    assert flights == [1, 4, 7]
    reference = gym.make(TOY_ID)
    ref_obs, _ = reference.reset(seed=507)
    np.testing.assert_array_equal(obs["state"], ref_obs["state"])
    _, reward, crashed, _, _ = env.step(np.array([-1.0], np.float32))
    assert crashed and reward == pytest.approx(-(-1.0 - TARGET) ** 2 - 2.0)
    _, reward, crashed, _, _ = env.step(np.array([0.0], np.float32))
    assert not crashed and reward == pytest.approx(-TARGET ** 2)
    unlabelled = TeacherFlights(gym.make(TOY_ID), first_seed=500, with_teacher=False)
    assert TEACHER_KEY not in unlabelled.observation_space.spaces and unlabelled.expert is None
    obs, _ = unlabelled.reset()
    assert TEACHER_KEY not in obs and obs[FLIGHT_KEY].tolist() == [0]
    with pytest.raises(ValueError, match="start_flight"):
        TeacherFlights(gym.make(TOY_ID), first_seed=0, worker=1, workers=3, start_flight=3)
    with pytest.raises(ValueError, match="crash_penalty"):
        TeacherFlights(gym.make(TOY_ID), first_seed=0, crash_penalty=-1.0)


def test_canyon_privileged_state_agrees_with_the_guardians_instruments():
    """Entries 0 and 1 (lateral offset / half-width, heading error) are what the env's own state
    vector reports (entries 5 and 4); all 59 entries are finite over a short expert flight."""
    env = TeacherFlights(gym.make(CANYON_RUN_ID, max_steps=60), first_seed=100_000)
    obs, info = env.reset()
    assert obs[PRIVILEGED_KEY].shape == (PRIVILEGED_SIZE,) == env.observation_space[PRIVILEGED_KEY].shape
    for _ in range(60):
        p = obs[PRIVILEGED_KEY]
        assert np.isfinite(p).all()
        assert p[0] == pytest.approx(obs["state"][5], abs=1e-5)
        assert p[1] == pytest.approx(obs["state"][4], abs=1e-5)
        obs, _, term, trunc, info = env.step(obs[TEACHER_KEY])
        if term or trunc:
            break
    np.testing.assert_array_equal(privileged_state(info), obs[PRIVILEGED_KEY])
    assert env_spec(CANYON_RUN_ID).privileged_state is not None


# --- the loop ---

def test_ppo_alone_raises_the_return_on_the_toy_env(toy_policy, tmp_path):
    """Without the teacher, 20 iterations of PPO move the stick towards the unseen target: the
    mean reward a frame (about -0.6 at the start, 0 at the optimum) loses two thirds of its
    gap. (Measured: -0.60 -> -0.07 over the first and last three; with actor_lr = 1e-9 it
    stays at -0.56.)"""
    cfg = toy_config(toy_policy, tmp_path / "run", iterations=20, **{
        "teacher.weight": 0.0, "ppo.actor_lr": 1e-2, "ppo.init_scale": 0.3})
    finetune(cfg)
    rewards = [r["frame_reward"] for r in train_lines(tmp_path / "run")]
    first, last = np.mean(rewards[:3]), np.mean(rewards[-3:])
    assert first < -0.3
    assert last > first / 3, rewards


def test_the_teacher_loss_pulls_towards_the_label(toy_policy, tmp_path):
    """With PPO's own terms in place, the teacher's weight makes the teacher loss fall, for each
    kind: the last iteration's logged loss_teacher is below a third of the first's (NLL: its
    excess over the floor log sigma that a perfect mean leaves)."""
    for kind in ("mse", "nll"):
        cfg = toy_config(toy_policy, tmp_path / kind, iterations=8, **{
            "teacher.weight": 5.0, "teacher.decay": 1.0, "teacher.loss": kind, "ppo.actor_lr": 3e-3})
        finetune(cfg)
        lines = train_lines(tmp_path / kind)
        floor = [math.log(r["exploration_scale"]) if kind == "nll" else 0.0 for r in lines]
        first, last = lines[0]["loss_teacher"] - floor[0], lines[-1]["loss_teacher"] - floor[-1]
        assert last < first / 3, (kind, [r["loss_teacher"] for r in lines])


def test_a_run_loads_as_a_guardian_and_flies_deterministically(toy_policy, tmp_path):
    """The run folder loads with GuardianPolicy.from_pretrained (its best checkpoint, chosen in
    closed loop), and two flights of it on one seed give the same actions."""
    cfg = toy_config(toy_policy, tmp_path / "run", iterations=2, **{
        "eval.episodes": 2, "eval.every": 1, "eval.metric": "reward"})
    final = finetune(cfg)
    assert final["best_checkpoint"] and final["first_eval"]["step"] == 0
    policy = GuardianPolicy.from_pretrained(tmp_path / "run")
    flights: list[list[np.ndarray]] = [[], []]
    for actions in flights:
        fly(NetworkPilot(policy, observation_key="camera", dt=0.1), gym.make(TOY_ID), 150,
            on_step=lambda t, into=actions: into.append(np.asarray(t.action).copy()))
    assert len(flights[0]) == STEPS
    np.testing.assert_array_equal(np.stack(flights[0]), np.stack(flights[1]))


def test_resume_after_a_kill_continues_as_the_unbroken_run(toy_policy, tmp_path):
    """A run stopped after iteration 2 and resumed to 4 logs the figures of an unbroken 4-iteration
    run (the toy's flights end with each batch, the torch RNG is restored, the seed stream goes
    on): same process, same machine, so equal to the last bit."""
    unbroken = toy_config(toy_policy, tmp_path / "a", iterations=4, save_every=1)
    finetune(unbroken)
    finetune(toy_config(toy_policy, tmp_path / "b", iterations=2, save_every=1))
    finetune(toy_config(toy_policy, tmp_path / "b", iterations=4, save_every=1, resume="true"))
    a, b = train_lines(tmp_path / "a"), train_lines(tmp_path / "b")
    assert [r["step"] for r in b] == [1, 2, 3, 4]
    keys = ("frame_reward", "loss_critic", "loss_objective")
    assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b]
    state = torch.load(tmp_path / "b" / "checkpoints" / "step_000004" / "training_state.pt", weights_only=True)
    # 4 batches of 64 frames over 2 slots, 16-step flights: each slot flew 8 flights
    assert json.loads(state["extra_json"])["next_flights"] == [16, 17]
    with pytest.raises(FileExistsError, match="resume"):
        finetune(toy_config(toy_policy, tmp_path / "b", iterations=5))


def test_the_vectorized_collector_collects_the_serial_ones_frames(toy_policy, tmp_path):
    """``collect.vectorized`` (one SyncVectorEnv under GymWrapper) flies the same slots, seeds
    and actions as the SerialEnv of one TorchRL env per slot: the batches are equal, key by
    key, across the flights' ends and resets (same process and RNG state)."""
    from torchrl.collectors import Collector

    from guardian_policy.training.finetune import build_collector_env, build_learner

    batches = {}
    for vectorized in (False, True):
        cfg = toy_config(toy_policy, tmp_path / "run", **{"collect.vectorized": str(vectorized).lower(),
                                                           "teacher.weight": 1.0})
        torch.manual_seed(0)
        learner = build_learner(cfg)
        env = build_collector_env(cfg, learner.guardian, start_flights=[4, 7])
        collector = Collector(env, learner.actor, frames_per_batch=64, total_frames=128)
        with torch.no_grad():
            batches[vectorized] = torch.cat([d.clone() for d in collector], dim=1)
        collector.shutdown()
    serial, vector = batches[False], batches[True]
    assert serial.shape == vector.shape == (2, 64)
    keys = sorted(serial.keys(True, True), key=str)
    assert keys == sorted(vector.keys(True, True), key=str)
    assert {TEACHER_KEY, PRIVILEGED_KEY, FLIGHT_KEY} <= set(keys)
    for k in keys:
        torch.testing.assert_close(vector[k], serial[k], atol=0, rtol=0, msg=f"{k}")
    # both slots flew four 16-step flights of their own stream (slot w: flights w, w + 2, ...)
    assert vector[FLIGHT_KEY][:, ::STEPS, 0].tolist() == [[4, 6, 8, 10], [7, 9, 11, 13]]


def test_vectorized_parallel_workers_collect_the_serial_slots_frames_in_slot_order():
    """``collect.vectorized`` with ``parallel``: two worker processes of two CanyonRun slots each
    collect, once flattened by ``as_slots``, the frames of the SerialEnv of the four slots (short
    flights, so that slots end and reset in the batch)."""
    from torchrl.collectors import Collector

    from guardian_policy.training.finetune import as_slots, build_collector_env, build_learner

    base = ["--collect.num_envs=4", "--collect.frames_per_batch=256", "--ppo.sequence_length=8",
            "--collect.env_kwargs={mode: regular, flight_distance: 700.0, max_steps: 25}", "--eval.episodes=0"]
    batches = {}
    for kind in (["--collect.parallel=false"], ["--collect.vectorized=true", "--collect.workers=2"]):
        cfg = parse_finetune_config([*base, *kind])
        torch.manual_seed(0)
        learner = build_learner(cfg)
        env = build_collector_env(cfg, learner.guardian, start_flights=[0, 1, 2, 3])
        collector = Collector(env, learner.actor, frames_per_batch=256, total_frames=256)
        with torch.no_grad():
            batches[kind[0]] = as_slots(next(iter(collector)).clone(), 4)
        collector.shutdown()
    serial, vector = batches.values()
    assert env.batch_size == (2, 2) and serial.shape == vector.shape == (4, 64)
    assert serial["next", "done"].sum() >= 8  # every slot ended twice
    for k in serial.keys(True, True):
        torch.testing.assert_close(vector[k], serial[k], atol=0, rtol=0, msg=f"{k}")
    with pytest.raises(ValueError, match="collect.workers must divide"):
        parse_finetune_config([*base, "--collect.vectorized=true", "--collect.workers=3"])


def test_next_flights_counts_a_finished_flight_as_done():
    data = TensorDict({FLIGHT_KEY: torch.tensor([[[3], [3]], [[4], [4]]]),
                       "next": TensorDict({"done": torch.tensor([[[False], [True]], [[False], [False]]])}, [2, 2])},
                      [2, 2])
    assert next_flights(data, workers=2) == [5, 4]


def test_teacher_losses_against_their_closed_forms():
    """``mse``: the mean squared difference of the guardian's deterministic action and the label;
    ``nll``: the Gaussian negative log-likelihood of atanh(label) around loc with the actor's
    sigma, both computed here by hand from the plain guardian's outputs; and the NLL is
    TanhNormal's own -log_prob of the label but for the tanh's Jacobian, a constant."""
    guardian = actor_policy("canyon_cfc")
    actor = guardian_actor(guardian, 0.2)
    reference = GuardianPolicy.from_pretrained("canyon_cfc", write_saliency=False, head_output_key="loc")
    gen = torch.Generator().manual_seed(1)
    label = torch.rand(2, 4, 2, generator=gen) * 1.8 - 0.9
    seq = TensorDict({"observation": torch.rand(2, 4, 3, 19, 33, generator=gen),
                      "state": 0.3 * torch.randn(2, 4, 9, generator=gen),
                      "is_init": torch.zeros(2, 4, 1, dtype=torch.bool), TEACHER_KEY: label}, [2, 4])
    with set_recurrent_mode(True), torch.no_grad():
        out = reference(seq.clone())
        mse, nll = teacher_loss(actor, seq, "mse"), teacher_loss(actor, seq, "nll")
        dist = actor.get_dist(seq.clone())
    assert float(mse) == pytest.approx(float(((out["action"] - label) ** 2).mean()), rel=1e-5)
    by_hand = 0.5 * ((torch.atanh(label) - out["loc"]) / 0.2) ** 2 + math.log(0.2)
    assert float(nll) == pytest.approx(float(by_hand.mean()), rel=1e-5)
    jacobian = torch.log1p(-label ** 2).sum(-1)  # log |d tanh / du| at u = atanh(a)
    log_prob = dist.log_prob(label)
    torch.testing.assert_close(-log_prob - jacobian - 2 * 0.5 * math.log(2 * math.pi),
                               by_hand.sum(-1), atol=1e-3, rtol=0)
    with pytest.raises(ValueError, match="kind"):
        teacher_loss(actor, seq, "l1")


def test_the_anchor_is_the_gaussian_kl_to_the_starting_policy():
    """0 at the start; a shift of the head's bias by delta gives delta^2 / (2 sigma0^2) per action;
    a scale sigma against sigma0 gives log(sigma0 / sigma) + sigma^2 / (2 sigma0^2) - 1/2."""
    actor, reference = guardian_actor(actor_policy("canyon_cfc"), 0.2), actor_policy("canyon_cfc")
    gen = torch.Generator().manual_seed(2)
    seq = TensorDict({"observation": torch.rand(2, 3, 3, 19, 33, generator=gen),
                      "state": 0.3 * torch.randn(2, 3, 9, generator=gen),
                      "is_init": torch.zeros(2, 3, 1, dtype=torch.bool)}, [2, 3])
    with torch.no_grad():
        assert float(anchor_loss(actor, reference, seq, 0.2)) == pytest.approx(0.0, abs=1e-7)
        actor_guardian(actor).action_head.bias += torch.tensor([0.1, -0.1])
        assert float(anchor_loss(actor, reference, seq, 0.2)) == pytest.approx(0.1 ** 2 / (2 * 0.2 ** 2), rel=1e-4)
        actor_guardian(actor).action_head.bias -= torch.tensor([0.1, -0.1])
        exploration_log_scale(actor).fill_(math.log(0.3))
        expected = math.log(0.2 / 0.3) + 0.3 ** 2 / (2 * 0.2 ** 2) - 0.5
        assert float(anchor_loss(actor, reference, seq, 0.2)) == pytest.approx(expected, rel=1e-5)


def test_the_anchor_holds_the_policy_where_ppo_would_move_it(toy_policy, tmp_path):
    """On the toy env PPO alone moves the stick far from the untrained policy's; with a heavy
    anchor the logged KL to the starting policy stays below a tenth of the unanchored run's."""
    kl = {}
    for weight in (0.0, 50.0):
        out = tmp_path / f"w{weight}"
        finetune(toy_config(toy_policy, out, iterations=6, **{
            "teacher.weight": 0.0, "teacher.anchor_weight": weight, "ppo.actor_lr": 1e-2, "ppo.init_scale": 0.3}))
        reference, moved = actor_policy(str(toy_policy)), actor_policy(str(out))
        seq = TensorDict({"observation": torch.rand(1, 4, 3, 8, 8),
                          "is_init": torch.zeros(1, 4, 1, dtype=torch.bool)}, [1, 4])
        with set_recurrent_mode(True), torch.no_grad():
            kl[weight] = float((moved(seq.clone())["loc"] - reference(seq.clone())["loc"]).pow(2).mean())
    assert kl[50.0] < kl[0.0] / 10, kl


# --- the recipe and the config ---

def test_the_recipe_flies_the_fine_tuning_and_validation_seeds():
    cfg = parse_finetune_config(["recipes/finetune_canyon_cfc.yaml"])
    spec = env_spec(cfg.collect.env_id)
    rows = {use: (lo, hi) for lo, hi, use in spec.reserved_seeds}
    lo, hi = rows["fine-tuning"]
    assert lo <= cfg.collect.first_seed and cfg.collect.first_seed + 10_000 <= hi
    lo, hi = rows["validation"]
    assert lo <= cfg.eval.first_seed and cfg.eval.first_seed + cfg.eval.episodes - 1 <= hi
    assert cfg.init_from == "canyon_cfc" and cfg.eval.metric == "crash_rate"


def test_the_configs_defaults_are_the_recipes():
    """FinetuneConfig() is recipes/finetune_canyon_cfc.yaml (what the benchmark flies without one)."""
    assert parse_finetune_config(["recipes/finetune_canyon_cfc.yaml"]) == FinetuneConfig()


@pytest.mark.parametrize(("override", "match"), [
    ("--collect.frames_per_batch=100", "frames_per_batch must be a multiple"),
    ("--ppo.gamma=1.5", "gamma"),
    ("--ppo.clip_epsilon=0", "clip_epsilon"),
    ("--teacher.decay=0", "teacher"),
    ("--collect.crash_penalty=-1", "crash_penalty"),
    ("--eval.env_id=guardian_policy/ForestTarget-v0", "eval.env_id"),
    ("--eval.first_seed=0", "eval.first_seed"),
    ("--iterations=0", "iterations"),
    ("--teacher.anchor_weight=-1", "anchor_weight"),
])
def test_bad_fields_are_refused_by_name(override, match):
    with pytest.raises((RecipeError, ValueError), match=match):
        parse_finetune_config(["recipes/finetune_canyon_cfc.yaml", override])


def test_the_teacher_weight_decays_to_its_floor():
    cfg = parse_finetune_config(["recipes/finetune_canyon_cfc.yaml", "--teacher.weight=1.0",
                                 "--teacher.decay=0.5", "--teacher.min_weight=0.1"])
    assert [cfg.teacher.at(k) for k in range(5)] == [1.0, 0.5, 0.25, 0.125, 0.1]
    assert math.isclose(parse_finetune_config(["recipes/finetune_canyon_cfc.yaml", "--teacher.weight=0"]).teacher.at(3), 0.0)
