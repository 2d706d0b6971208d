"""``guardian-policy finetune RECIPE [--a.b=value ...] [--resume]``: closed-loop fine-tuning.

A behaviour-cloned guardian imitates decisions it cannot always observe (the privileged
expert picks a passage from geometry the ray image does not resolve); fine-tuning lets it
optimize its own return from its own observations, starting from the cloned weights and
keeping the teacher as a guide (teacher-guided RL: ADVISOR, Weihs et al. 2021; TGRL, Shenfeld
et al. 2023; asymmetric actor-critic, Pinto et al. 2018). One iteration, on TorchRL's parts:

1. TorchRL's ``Collector`` (formerly ``SyncDataCollector``) flies ``collect.num_envs`` flights
   side by side (``ParallelEnv`` of
   :class:`~guardian_policy.training.finetune_env.TeacherFlights`, with ``InitTracker`` and
   the guardian's primer) with the stochastic actor of
   :func:`~guardian_policy.training.finetune_modules.guardian_actor`, and returns
   ``(num_envs, T)`` frames, each with the teacher's label and the privileged state.
2. ``GAE`` over those frames with the asymmetric critic (which reads the privileged state).
3. The frames are cut into sequences of ``ppo.sequence_length`` and put in a
   ``TensorDictReplayBuffer``; ``ppo.epochs`` passes of minibatches optimize, in recurrent
   mode (``set_recurrent_mode(True)``, each sequence from its stored recurrent state)::

       loss = ClipPPOLoss (objective + critic_coeff x value + entropy)
              + w_k x teacher loss                                 w_k = teacher.at(k)
              + teacher.anchor_weight x KL(pi || pi_0)             pi_0: the starting policy

   The teacher loss (``teacher.loss``) is ADVISOR's: the negative log-likelihood of the
   privileged expert's action under the actor (``"nll"``), or the MSE of the guardian's
   deterministic action to it (``"mse"``); see
   :func:`~guardian_policy.training.finetune_modules.teacher_loss`.

   For the first ``ppo.critic_warmup`` iterations only the value loss is optimized.
4. Every ``eval.every`` iterations the deterministic guardian flies the validation seeds; the
   best by ``eval.metric`` is the run's ``best.json``, so ``GuardianPolicy.from_pretrained(
   output_dir)`` loads it. Checkpoints are written atomically (:mod:`.checkpoint`);
   ``--resume`` continues from the last one with the same seed stream: each collector slot
   restarts the flight it was flying, the torch RNG (exploration noise, minibatch order) is
   restored.

Examples::

    guardian-policy finetune recipes/finetune_canyon_cfc.yaml
    guardian-policy finetune recipes/finetune_canyon_cfc.yaml --iterations=20 --output_dir=runs/try
    guardian-policy finetune recipes/finetune_canyon_cfc.yaml --output_dir=runs/try --resume
"""

from __future__ import annotations

import functools
import json
import shlex
import sys
import time
from dataclasses import dataclass
from typing import Any

import draccus
import gymnasium as gym
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv
from torchrl.modules import ProbabilisticActor, ValueOperator, set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from guardian_policy.envs.torchrl_adapter import policy_primers, torchrl_env
from guardian_policy.policies.modeling_guardian import GuardianPolicy
from guardian_policy.training import checkpoint as ckpt
from guardian_policy.training.config import METRICS
from guardian_policy.training.evaluation import evaluate_policy, figure_names
from guardian_policy.training.finetune_config import FinetuneConfig, parse_finetune_config
from guardian_policy.training.finetune_env import FLIGHT_KEY, PRIVILEGED_KEY, TeacherFlights
from guardian_policy.training.finetune_modules import (
    LOG_PROB_KEY,
    actor_policy,
    anchor_loss,
    exploration_log_scale,
    guardian_actor,
    privileged_critic,
    teacher_loss,
)
from guardian_policy.training.loop import prepare_run_dir, truncate_metrics
from guardian_policy.utils.recipes import RecipeError, run_recipe_command

__all__ = ["RecipeError", "as_slots", "build_collector_env", "finetune", "main", "parse_finetune_config"]

USAGE = "usage: guardian-policy finetune RECIPE.yaml [--a.b=value ...] [--resume]  (--help: fields)"


def teacher_flights(env_id: str, env_kwargs: dict[str, Any], *, first_seed: int, worker: int, workers: int,
                    start_flight: int, crash_penalty: float, with_teacher: bool = True) -> TeacherFlights:
    """One collector slot as a gymnasium env: ``gymnasium.make(env_id)`` under :class:`TeacherFlights`."""
    return TeacherFlights(gym.make(env_id, **env_kwargs), first_seed=first_seed, worker=worker,
                          workers=workers, start_flight=start_flight, crash_penalty=crash_penalty,
                          with_teacher=with_teacher)


def flight_env(env_id: str, env_kwargs: dict[str, Any], *, first_seed: int, worker: int, workers: int,
               start_flight: int, crash_penalty: float, with_teacher: bool = True) -> TransformedEnv:
    """One collector slot (:func:`teacher_flights`) as a TorchRL env with the guardian's keys
    (:func:`~guardian_policy.envs.torchrl_env`)."""
    return torchrl_env(teacher_flights(env_id, env_kwargs, first_seed=first_seed, worker=worker, workers=workers,
                                       start_flight=start_flight, crash_penalty=crash_penalty,
                                       with_teacher=with_teacher), check_carried_state=False)


def vector_flights(env_id: str, env_kwargs: dict[str, Any], slots: list[int], start_flights: list[int], *,
                   first_seed: int, workers: int, crash_penalty: float, with_teacher: bool = True) -> TransformedEnv:
    """Collector slots ``slots`` (their first flights ``start_flights``) as one gymnasium
    ``SyncVectorEnv`` of :func:`teacher_flights` under TorchRL's ``GymWrapper``: a TorchRL env of
    batch size ``(len(slots),)`` with the guardian's keys."""
    makers = [functools.partial(teacher_flights, env_id, env_kwargs, first_seed=first_seed, worker=w, workers=workers,
                                start_flight=f, crash_penalty=crash_penalty, with_teacher=with_teacher)
              for w, f in zip(slots, start_flights, strict=True)]
    # TorchRL resets the slots that ended itself, by mask: the vector env must not
    vec = gym.vector.SyncVectorEnv(makers, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    return torchrl_env(vec, check_carried_state=False)


def build_collector_env(cfg: FinetuneConfig, guardian: GuardianPolicy,
                        start_flights: list[int] | None = None, with_teacher: bool | None = None) -> TransformedEnv:
    """``collect.num_envs`` slots with the guardian's primer: a ``ParallelEnv`` or ``SerialEnv``
    of one TorchRL env per slot, or with ``collect.vectorized`` one :func:`vector_flights` of
    them all, or a ``ParallelEnv`` of ``collect.workers`` of them (``parallel``).

    Args:
        start_flights: the flight each slot starts with (None: slot ``w`` starts with flight ``w``).
        with_teacher: label the frames with the expert's action (None: where the run's teacher
            term is on, ``teacher.weight > 0``).

    Returns:
        a TorchRL env of batch size ``(num_envs,)``, or ``(workers, num_envs / workers)`` for a
        vectorized parallel one (slot ``w`` at ``divmod(w, num_envs / workers)``; what it
        collects, :func:`as_slots` makes ``(num_envs, T)``).
    """
    c = cfg.collect
    starts = list(range(c.num_envs)) if start_flights is None else list(start_flights)
    if len(starts) != c.num_envs:
        raise ValueError(f"start_flights must hold one flight per slot ({c.num_envs}). Got {starts}.")
    teacher = cfg.teacher.weight > 0 if with_teacher is None else with_teacher
    kw = {"first_seed": c.first_seed, "workers": c.num_envs, "crash_penalty": c.crash_penalty,
          "with_teacher": teacher}
    if c.vectorized:
        groups = c.workers if c.parallel else 1
        per = c.num_envs // groups
        makers = [functools.partial(vector_flights, c.env_id, dict(c.env_kwargs), list(range(g * per, (g + 1) * per)),
                                    starts[g * per:(g + 1) * per], **kw) for g in range(groups)]
        batched = ParallelEnv(groups, makers, mp_start_method="spawn") if c.parallel else makers[0]()
    else:
        makers = [functools.partial(flight_env, c.env_id, dict(c.env_kwargs), worker=w, start_flight=starts[w],
                                    **kw) for w in range(c.num_envs)]
        batched = (ParallelEnv(c.num_envs, makers, mp_start_method="spawn") if c.parallel
                   else SerialEnv(c.num_envs, makers))
    return TransformedEnv(batched, *policy_primers(guardian))


def as_slots(data: TensorDictBase, num_envs: int) -> TensorDictBase:
    """A collected batch as ``(num_envs, T)``, slot by slot (the ``(workers, slots, T)`` of a
    vectorized parallel collector flattened in slot order)."""
    return data if data.batch_dims == 2 else data.reshape(num_envs, -1)


def next_flights(data: TensorDictBase, workers: int) -> list[int]:
    """The flight each slot flies after ``data`` (N, T): its last frame's flight, or the next
    of its stream where that frame ended the flight."""
    last = data[:, -1]
    flights = last[FLIGHT_KEY].reshape(-1).tolist()
    done = last["next", "done"].reshape(-1).tolist()
    return [int(k) + (workers if d else 0) for k, d in zip(flights, done, strict=True)]


def batch_figures(data: TensorDictBase) -> dict[str, float]:
    """What one iteration's frames show: mean fine-tuning reward a frame, flights ended and
    ``crash_share``, the share of them that terminated (CanyonRun terminates on a crash only;
    NaN where none ended)."""
    ended = int(data["next", "done"].sum())
    crashed = int(data["next", "terminated"].sum())
    return {"frame_reward": float(data["next", "reward"].mean()), "flights_ended": ended,
            "crash_share": crashed / ended if ended else float("nan")}


def ppo_epochs(loss_module: ClipPPOLoss, actor: ProbabilisticActor, buffer: TensorDictReplayBuffer,
               optimizer: torch.optim.Optimizer, *, epochs: int, max_grad_norm: float, train_actor: bool,
               teacher_weight: float, teacher_kind: str = "nll",
               anchor: tuple[GuardianPolicy, float, float] | None = None) -> dict[str, float]:
    """``epochs`` passes over the sequences in ``buffer``, one optimizer step a minibatch (its
    gradient clipped to ``max_grad_norm``), in recurrent mode; return the mean of each logged
    loss term over the steps.

    The value loss is always optimized; with ``train_actor`` PPO's objective (and entropy) and,
    with ``teacher_weight > 0``, ``teacher_weight x`` :func:`teacher_loss` (of ``teacher_kind``)
    and, with ``anchor = (reference, weight, reference_scale)``, ``weight x`` :func:`anchor_loss`
    join it.
    """
    params = [p for g in optimizer.param_groups for p in g["params"]]
    sums: dict[str, float] = {}
    steps = 0
    for _ in range(epochs):
        for batch in buffer:
            with set_recurrent_mode(True):
                losses = loss_module(batch)
            total = losses["loss_critic"]
            parts = {"loss_critic": losses["loss_critic"]}
            if train_actor:
                total = total + losses["loss_objective"] + losses.get("loss_entropy", 0.0)
                parts["loss_objective"] = losses["loss_objective"]
                if teacher_weight > 0:
                    parts["loss_teacher"] = teacher_loss(actor, batch, teacher_kind)
                    total = total + teacher_weight * parts["loss_teacher"]
                if anchor is not None and anchor[1] > 0:
                    parts["loss_anchor"] = anchor_loss(actor, anchor[0], batch, anchor[2])
                    total = total + anchor[1] * parts["loss_anchor"]
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
            optimizer.step()
            for k, v in {**parts, "clip_fraction": losses.get("clip_fraction", torch.nan),
                         "kl_approx": losses.get("kl_approx", torch.nan)}.items():
                sums[k] = sums.get(k, 0.0) + float(torch.as_tensor(v).detach())
            steps += 1
    return {k: v / max(steps, 1) for k, v in sums.items()}


@dataclass
class Learner:
    """What one run optimizes: the guardian inside its actor, the critic, their optimizer,
    PPO's loss, GAE and the buffer of sequences."""

    guardian: GuardianPolicy
    actor: ProbabilisticActor
    critic: ValueOperator
    optimizer: torch.optim.Optimizer
    loss_module: ClipPPOLoss
    advantage: GAE
    buffer: TensorDictReplayBuffer
    reference: GuardianPolicy | None
    """The frozen starting guardian of the KL anchor (None without ``teacher.anchor_weight``)."""

    def anchor(self, cfg: FinetuneConfig) -> tuple[GuardianPolicy, float, float] | None:
        """``ppo_epochs``' ``anchor`` argument for ``cfg`` (None without an anchor)."""
        if self.reference is None:
            return None
        return self.reference, cfg.teacher.anchor_weight, cfg.ppo.init_scale


def build_learner(cfg: FinetuneConfig) -> Learner:
    """The :class:`Learner` of ``cfg``, the guardian loaded from ``cfg.init_from`` and the
    critic sized by the env's privileged state (one reset of ``collect.env_id``)."""
    guardian = actor_policy(cfg.init_from)
    actor = guardian_actor(guardian, cfg.ppo.init_scale)
    probe = TeacherFlights(gym.make(cfg.collect.env_id, **cfg.collect.env_kwargs), first_seed=cfg.collect.first_seed,
                           with_teacher=False)
    privileged_size = probe.observation_space[PRIVILEGED_KEY].shape[0]
    probe.close()
    critic = privileged_critic(privileged_size, cfg.ppo.critic_hidden)
    optimizer = torch.optim.Adam([
        {"params": list(actor.parameters()), "lr": cfg.ppo.actor_lr},
        {"params": list(critic.parameters()), "lr": cfg.ppo.critic_lr},
    ])
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=cfg.ppo.clip_epsilon,
                              entropy_bonus=cfg.ppo.entropy_coeff > 0, entropy_coeff=cfg.ppo.entropy_coeff,
                              critic_coeff=cfg.ppo.critic_coeff, normalize_advantage=True,
                              loss_critic_type="smooth_l1")
    loss_module.set_keys(sample_log_prob=LOG_PROB_KEY)
    advantage = GAE(gamma=cfg.ppo.gamma, lmbda=cfg.ppo.lmbda, value_network=critic, average_gae=False)
    n_seq = cfg.collect.frames_per_batch // cfg.ppo.sequence_length
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(n_seq), sampler=SamplerWithoutReplacement(),
                                    batch_size=min(cfg.ppo.minibatch_sequences, n_seq))
    reference = None
    if cfg.teacher.anchor_weight > 0:
        reference = actor_policy(cfg.init_from).eval().requires_grad_(False)
    return Learner(guardian, actor, critic, optimizer, loss_module, advantage, buffer, reference)


def fill_buffer(buffer: TensorDictReplayBuffer, data: TensorDictBase, sequence_length: int) -> None:
    """Replace ``buffer``'s content by ``data`` (N, T) cut into (N T / L, L) sequences."""
    buffer.empty()
    buffer.extend(data.reshape(data.shape[0], -1, sequence_length).reshape(-1, sequence_length))


def _score(cfg: FinetuneConfig, record: dict[str, Any]) -> float:
    return METRICS[cfg.eval.metric] * record[cfg.eval.metric]


def finetune(cfg: FinetuneConfig, *, command: str | None = None) -> dict[str, Any]:
    """Fine-tune ``cfg.init_from`` as the module docstring says; return the final metrics
    (also written to ``output_dir/final_metrics.json``)."""
    torch.set_num_threads(cfg.num_threads)
    run_dir = prepare_run_dir(cfg)
    config_yaml = draccus.dump(cfg)
    torch.manual_seed(cfg.seed)
    learner = build_learner(cfg)
    guardian, actor, critic, optimizer = learner.guardian, learner.actor, learner.critic, learner.optimizer
    start, extra = 0, {}
    last = ckpt.read_pointer(run_dir) if cfg.resume else None
    if cfg.resume and last is None:
        raise FileNotFoundError(f"resume: output_dir {run_dir} holds no checkpoint (checkpoints/last.json).")
    if last is not None:
        start, extra = ckpt.load_checkpoint(last["path"], guardian, optimizer, None,
                                            modules={"actor": actor, "critic": critic})
    else:
        (run_dir / ckpt.CONFIG_YAML).write_text(config_yaml)
    best = extra.get("best")
    flights = extra.get("next_flights")
    wall_before = float(extra.get("wall_s", 0.0))

    from torch.utils.tensorboard import SummaryWriter  # noqa: PLC0415 -- loads only for a run

    metrics_path = run_dir / "metrics.jsonl"
    truncate_metrics(metrics_path, start)
    writer = SummaryWriter(str(run_dir / "tb"), purge_step=start + 1 if start else None)

    def log(record: dict[str, Any]) -> None:
        with open(metrics_path, "a") as f:
            f.write(json.dumps(record) + "\n")
        for k, v in record.items():
            if isinstance(v, int | float) and k != "step":
                writer.add_scalar(f"{record['kind']}/{k}", v, record["step"])

    env = build_collector_env(cfg, guardian, flights)
    collector = Collector(env, actor, frames_per_batch=cfg.collect.frames_per_batch, total_frames=-1)
    loss_module, advantage, buffer = learner.loss_module, learner.advantage, learner.buffer

    def evaluate(iteration: int) -> dict[str, Any]:
        e = cfg.eval
        flown = GuardianPolicy(guardian.config, write_saliency=False)  # the deterministic guardian
        flown.load_state_dict(guardian.state_dict())
        res = evaluate_policy(flown, range(e.first_seed, e.first_seed + e.episodes), env_id=e.env_id,
                              env_kwargs=e.env_kwargs, observation_key=e.observation_key,
                              reset_options=e.reset_options or None)
        record = {"kind": "eval", "step": iteration,
                  **{k: res[k] for k in [*figure_names(res["per_episode"]), "mean_steps", "wall_s"]}}
        log(record)
        return record

    def save(iteration: int, eval_record: dict[str, Any] | None, flights: list[int]) -> None:
        nonlocal best
        if eval_record is not None and (best is None or _score(cfg, eval_record) > _score(cfg, best)):
            best = eval_record
        wall = wall_before + time.perf_counter() - t_start
        path = ckpt.save_checkpoint(run_dir, iteration, guardian, optimizer, None, config_yaml,
                                    {"best": best, "wall_s": wall, "next_flights": flights},
                                    modules={"actor": actor, "critic": critic})
        if best is not None and best["step"] == iteration:
            ckpt.mark_best(run_dir, path, best)
        ckpt.prune_checkpoints(run_dir, cfg.keep_last)

    t_start = time.perf_counter()
    if start == 0 and cfg.eval.episodes and cfg.eval.every:
        save(0, evaluate(0), list(range(cfg.collect.num_envs)))  # the starting point, for the curve
    bar = tqdm(total=cfg.iterations, initial=start, desc="finetune", unit="it", disable=not cfg.progress,
               file=sys.stderr)
    iteration = start
    frames = iter(collector)
    try:
        while iteration < cfg.iterations:
            t0 = time.perf_counter()
            with torch.no_grad():  # the collector keeps the graph of its policy calls otherwise
                data = as_slots(next(frames), cfg.collect.num_envs)
            t_collect = time.perf_counter() - t0
            with torch.no_grad():
                advantage(data)
            fill_buffer(buffer, data, cfg.ppo.sequence_length)
            warm = iteration < cfg.ppo.critic_warmup
            weight = 0.0 if warm else cfg.teacher.at(iteration - cfg.ppo.critic_warmup)
            t1 = time.perf_counter()
            means = ppo_epochs(loss_module, actor, buffer, optimizer, epochs=cfg.ppo.epochs,
                               max_grad_norm=cfg.ppo.max_grad_norm, train_actor=not warm,
                               teacher_weight=weight, teacher_kind=cfg.teacher.loss, anchor=learner.anchor(cfg))
            t_optim = time.perf_counter() - t1
            collector.update_policy_weights_()
            iteration += 1
            flights = next_flights(data, cfg.collect.num_envs)
            scale = exploration_log_scale(actor).exp().tolist()
            record = {"kind": "train", "step": iteration, **batch_figures(data),
                      **means, "teacher_weight": weight,
                      "exploration_scale": sum(scale) / len(scale),
                      "collected_frames_per_s": data.numel() / t_collect,
                      "optimized_frames_per_s": cfg.ppo.epochs * data.numel() / t_optim}
            log(record)
            bar.update(1)
            bar.set_postfix(crash=f"{record['crash_share']:.2f}", reward=f"{record['frame_reward']:.4f}",
                            refresh=False)
            is_eval = cfg.eval.episodes and (iteration == cfg.iterations
                                             or (cfg.eval.every and iteration % cfg.eval.every == 0))
            if is_eval:
                save(iteration, evaluate(iteration), flights)
            elif iteration % cfg.save_every == 0:
                save(iteration, None, flights)
    finally:
        bar.close()
        collector.shutdown()
        writer.close()
    if cfg.eval.episodes == 0 and iteration % cfg.save_every:
        save(iteration, None, flights)
    lines = [json.loads(ln) for ln in metrics_path.read_text().splitlines() if ln.strip()]
    final = {
        "iterations": iteration, "frames": iteration * cfg.collect.frames_per_batch,
        "wall_s": wall_before + time.perf_counter() - t_start,
        "first_eval": next((r for r in lines if r["kind"] == "eval"), None),
        "last_eval": next((r for r in reversed(lines) if r["kind"] == "eval"), None),
        "best": best, "best_checkpoint": (ckpt.read_pointer(run_dir, "best") or {}).get("path"),
        "command": command,
    }
    ckpt.atomic_write_text(run_dir / "final_metrics.json", json.dumps(final, indent=2) + "\n")
    return final


def run(argv: list[str], command: str | None = None) -> dict[str, Any]:
    """Parse ``argv`` and fine-tune; return the final metrics."""
    cfg = parse_finetune_config(argv)
    return finetune(cfg, command=command or "guardian-policy finetune " + shlex.join(argv))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``guardian-policy finetune``; returns the exit status."""
    def go(args: list[str], command: str) -> int:
        final = run(args, command)
        print(json.dumps({k: final[k] for k in ("iterations", "frames", "wall_s", "best_checkpoint")}))
        return 0

    return run_recipe_command("finetune", argv, USAGE, go, "interrupted: resume with the same command and --resume")


if __name__ == "__main__":
    sys.exit(main())
