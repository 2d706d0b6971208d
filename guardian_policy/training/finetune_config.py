"""The fine-tuning config: draccus dataclasses that ``recipes/finetune_*.yaml`` and
``--a.b=value`` fill (``guardian-policy finetune RECIPE``).

Defaults are the recipe's (``recipes/finetune_canyon_cfc.yaml``); every field is documented
where it is declared.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from guardian_policy.envs.canyon.spec import CANYON_RUN_ID
from guardian_policy.training.config import EvalConfig
from guardian_policy.utils.checks import check_real
from guardian_policy.utils.recipes import parse_recipe

FINETUNE_SECTION = "collect"
"""The section that tells a fine-tuning recipe from a training one (``train_config.yaml`` of a
checkpoint holds either)."""


TEACHER_LOSSES = ("nll", "mse")
"""The kinds of teacher loss (:func:`~guardian_policy.training.finetune_modules.teacher_loss`)."""


def _check_fields(prefix: str, obj: Any, *, positive: tuple[str, ...] = (), at_least: int | None = None,
                  integers: tuple[str, ...] = (), non_negative: tuple[str, ...] = ()) -> None:
    """``positive`` fields must be finite reals > 0, ``non_negative`` ones finite reals >= 0,
    ``integers`` ints >= ``at_least``; errors name ``prefix + field`` and the value."""
    for name in positive:
        check_real(prefix + name, getattr(obj, name), 0.0, low_open=True)
    for name in non_negative:
        check_real(prefix + name, getattr(obj, name), 0.0)
    for name in integers:
        value = getattr(obj, name)
        if isinstance(value, bool) or not (isinstance(value, int) and value >= at_least):
            raise ValueError(f"{prefix}{name} must be an integer >= {at_least}. Got {value!r}.")


@dataclass
class CollectConfig:
    """The collector: flights of the fine-tuning seed stream, in parallel."""

    env_id: str = CANYON_RUN_ID
    env_kwargs: dict[str, Any] = field(
        default_factory=lambda: {"mode": "regular", "aircraft": "f16", "control_rate": 20.0})
    """Keyword arguments of ``gymnasium.make``."""
    num_envs: int = 2
    """Flights flown side by side (TorchRL ``ParallelEnv`` workers, or ``SerialEnv`` with
    ``parallel: false``)."""
    parallel: bool = True
    """Worker processes (``ParallelEnv``): one per flight, or with ``vectorized`` ``workers`` of
    them; false: all flights in this process (``SerialEnv``, or one vector env)."""
    vectorized: bool = False
    """Flights stepped together as one gymnasium ``SyncVectorEnv`` (autoreset off) that TorchRL's
    ``GymWrapper`` takes as one batched env, where ``ParallelEnv`` and ``SerialEnv`` hold a TorchRL
    env per flight: one tensordict a step for all of them. With ``parallel``, ``workers``
    processes hold ``num_envs / workers`` flights each. The same flights, seeds and frames
    either way; ``guardian-policy bench finetune --collectors`` times the kinds side by side."""
    workers: int = 2
    """Worker processes of a ``vectorized`` and ``parallel`` collector (a divisor of ``num_envs``)."""
    frames_per_batch: int = 2048
    """Frames collected per iteration, over all flights; a multiple of
    ``num_envs * ppo.sequence_length``."""
    first_seed: int = 100_000
    """World seed of flight 0; flight ``k`` flies ``first_seed + k`` (CanyonRun's fine-tuning
    seeds 100000..199999 in the seeds table of :mod:`guardian_policy.training.config`)."""
    crash_penalty: float = 5.0
    """Subtracted from the env's reward on the step that crashes: the fine-tuning reward is the
    paper's (+0.5 a waypoint, +0.0001 a step) minus this. 5.0 is ten waypoints, about half a
    9 km flight's: a crash late in a flight, with few waypoints left to lose, still costs
    as much as the waypoints an early one forgoes. The reported figures use the paper's reward."""

    def __post_init__(self) -> None:
        _check_fields("collect.", self, integers=("num_envs", "frames_per_batch", "workers"), at_least=1,
                      non_negative=("crash_penalty",))
        _check_fields("collect.", self, integers=("first_seed",), at_least=0)
        if self.vectorized and self.parallel and self.num_envs % self.workers:
            raise ValueError(f"collect.workers must divide collect.num_envs = {self.num_envs} (each worker "
                             f"of a vectorized parallel collector flies as many flights). Got {self.workers}.")


@dataclass
class PPOConfig:
    """Clipped PPO (TorchRL's ``ClipPPOLoss``) with GAE, on sequences for the recurrent actor."""

    gamma: float = 0.995
    """Discount per control step: at 20 Hz a horizon of about 10 s, 1.1 km of flight, beyond
    the ray image's 800 m."""
    lmbda: float = 0.95
    """GAE's lambda."""
    clip_epsilon: float = 0.1
    """PPO's ratio clip."""
    epochs: int = 4
    """Passes over each iteration's frames."""
    sequence_length: int = 32
    """Frames per sequence of the recurrent loss: each starts from the recurrent state stored
    when it was collected (TorchRL's recurrent mode)."""
    minibatch_sequences: int = 16
    """Sequences per optimizer step."""
    actor_lr: float = 3e-5
    """Adam's step size for the guardian (small: it starts from a cloned policy)."""
    critic_lr: float = 1e-3
    """Adam's step size for the value network."""
    critic_warmup: int = 3
    """Iterations that train only the critic before the actor moves (its first advantages
    would be noise)."""
    init_scale: float = 0.1
    """Initial standard deviation of the exploration noise, before the tanh (per action)."""
    entropy_coeff: float = 0.0
    """Weight of the entropy bonus."""
    critic_coeff: float = 1.0
    """Weight of the value loss."""
    max_grad_norm: float = 1.0
    """Gradient clipping of each optimizer step."""
    critic_hidden: int = 256
    """Width of the critic's two hidden layers."""

    def __post_init__(self) -> None:
        _check_fields("ppo.", self, positive=("clip_epsilon", "actor_lr", "critic_lr", "init_scale",
                                              "critic_coeff", "max_grad_norm"),
                      integers=("epochs", "sequence_length", "minibatch_sequences", "critic_hidden"), at_least=1,
                      non_negative=("entropy_coeff",))
        _check_fields("ppo.", self, integers=("critic_warmup",), at_least=0)
        for name in ("gamma", "lmbda"):
            check_real(f"ppo.{name}", getattr(self, name), 0.0, 1.0, low_open=True)


@dataclass
class TeacherConfig:
    """Teacher guidance: an imitation loss towards the privileged expert's label of the
    collected frames, added to PPO's, with a weight that decays per iteration."""

    loss: str = "nll"
    """``nll``: the negative log-likelihood of the label under the actor (ADVISOR's imitation
    term; its gradient has PPO's scale); ``mse``: the squared error of the deterministic action
    (outweighed by PPO about 1 / sigma times over)."""
    weight: float = 0.0
    """Weight of the teacher loss at iteration 0 (0: none). The recipe's 0 is measured: an
    online teacher term let the guardian drift (docs/finetune_log.md, runs A and B)."""
    decay: float = 0.98
    """Factor applied to the weight after each iteration (1: constant)."""
    min_weight: float = 0.05
    """The weight never decays below this."""
    anchor_weight: float = 1.0
    """Weight of ``KL(pi || pi_0)``, the actor's distance from the policy it started from
    (``init_from`` with ``ppo.init_scale``), on the collected frames; constant (0: none)."""

    def __post_init__(self) -> None:
        if self.loss not in TEACHER_LOSSES:
            raise ValueError(f"teacher.loss must be one of {TEACHER_LOSSES}. Got {self.loss!r}.")
        _check_fields("teacher.", self, non_negative=("weight", "min_weight", "anchor_weight"))
        check_real("teacher.decay", self.decay, 0.0, 1.0, low_open=True)

    def at(self, iteration: int) -> float:
        """The weight at ``iteration`` (0-based)."""
        return max(self.weight * self.decay ** iteration, min(self.min_weight, self.weight))


@dataclass
class FinetuneConfig:
    """``guardian-policy finetune RECIPE [--a.b=value ...]``: closed-loop fine-tuning of a guardian."""

    init_from: str = "canyon_cfc"
    """The policy fine-tuned: a shipped name, a folder, or a training run (its best checkpoint).
    Its ``action_head`` must be ``tanh`` (the actor's TanhNormal is built on it)."""
    collect: CollectConfig = field(default_factory=CollectConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    eval: EvalConfig = field(default_factory=lambda: EvalConfig(every=15, episodes=40, metric="crash_rate"))
    """Closed-loop checkpoint choice: the deterministic guardian flies the validation seeds every
    ``every`` iterations (``every`` counts iterations here). ``metric: crash_rate`` is
    minimized, the others maximized."""
    output_dir: str = "runs/finetune_canyon_cfc"
    """Run folder: config, checkpoints (``GuardianPolicy.from_pretrained`` loads the run),
    ``metrics.jsonl``, TensorBoard events under ``tb/``."""
    iterations: int = 100
    """Collect-and-optimize iterations (``iterations * collect.frames_per_batch`` frames)."""
    seed: int = 0
    """Seeds the critic's initialization, the exploration noise and the minibatch order."""
    save_every: int = 5
    """Write a resumable checkpoint every this many iterations (and at the end)."""
    keep_last: int = 2
    """Periodic checkpoints kept (the best one is kept besides)."""
    num_threads: int = 1
    """torch intra-op threads of the learner."""
    progress: bool = True
    """Show a tqdm progress bar."""
    resume: bool = False
    """Continue the run in ``output_dir`` from its last checkpoint."""
    overwrite: bool = False
    """Delete an existing ``output_dir`` first."""

    def __post_init__(self) -> None:
        _check_fields("", self, integers=("iterations", "save_every", "keep_last", "num_threads"), at_least=1)
        if self.resume and self.overwrite:
            raise ValueError("resume and overwrite must not both be true. Got both.")
        chunk = self.collect.num_envs * self.ppo.sequence_length
        if self.collect.frames_per_batch % chunk:
            raise ValueError(f"collect.frames_per_batch must be a multiple of collect.num_envs x "
                             f"ppo.sequence_length = {chunk}. Got {self.collect.frames_per_batch}.")
        if self.eval.env_id != self.collect.env_id:
            raise ValueError(f"eval.env_id must be the env fine-tuned on, collect.env_id "
                             f"{self.collect.env_id!r}. Got {self.eval.env_id!r}.")


def parse_finetune_config(argv: list[str]) -> FinetuneConfig:
    """FinetuneConfig from ``[RECIPE, --overrides...]``; a bare ``--resume`` means ``--resume=true``."""
    return parse_recipe(FinetuneConfig, argv, flags=("resume", "overwrite"))
